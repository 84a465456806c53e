"""softpose: object pose from one image by physics-settled inverse graphics.

The Python door to the Rust softpose. Images are numpy arrays (H x W x 3 or H x W x 4,
uint8), poses are 7-vectors x, y, z, qw, qx, qy, qz (metres, unit quaternion, world frame:
the bin's) or 4x4 matrices, cameras are camera.json paths or (K, world_from_camera) pairs.
Keyword options are the command line's flags (``steps=100`` is ``--steps 100``), parsed,
defaulted and refused by the same Rust code, with the same messages.

    import softpose
    scene = softpose.generate(count=1, seed=0)[0]
    result = softpose.refine(scene.image, scene.camera, sampler="mala", seed=0)
    print(result.pose7, result.mean_l1)
"""

from __future__ import annotations

import json
import os
import pathlib
import stat
import tempfile
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

# Mesa's Vulkan loader complains on every device creation without a runtime directory.
if not os.environ.get("XDG_RUNTIME_DIR"):
    _runtime = tempfile.mkdtemp(prefix="softpose-runtime-")
    os.chmod(_runtime, stat.S_IRWXU)
    os.environ["XDG_RUNTIME_DIR"] = _runtime

from . import _softpose  # noqa: E402
from ._softpose import SoftposeError  # noqa: E402

__all__ = [
    "Camera",
    "Result",
    "Scene",
    "SoftRenderer",
    "SoftposeError",
    "cli",
    "generate",
    "matrix_from_pose7",
    "pose7_from_matrix",
    "refine",
    "settle",
]

PathLike = Union[str, os.PathLike]


# ----------------------------------------------------------------------------------------------
# Poses
# ----------------------------------------------------------------------------------------------


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _matrix_to_quat(r: np.ndarray) -> np.ndarray:
    # Shepperd's method: the largest of w, x, y, z first, for accuracy.
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q if q[0] >= 0 else -q


def matrix_from_pose7(pose7: Sequence[float]) -> np.ndarray:
    """The 4x4 world_from_object matrix of x, y, z, qw, qx, qy, qz."""
    p = np.asarray(pose7, dtype=float)
    m = np.eye(4)
    m[:3, :3] = _quat_to_matrix(p[3:7])
    m[:3, 3] = p[:3]
    return m


def pose7_from_matrix(matrix: np.ndarray) -> np.ndarray:
    """x, y, z, qw, qx, qy, qz (qw >= 0) of a 4x4 rigid transform."""
    m = np.asarray(matrix, dtype=float)
    return np.concatenate([m[:3, 3], _matrix_to_quat(m[:3, :3])])


def _pose7(pose: Any) -> List[float]:
    a = np.asarray(pose, dtype=float)
    if a.shape == (4, 4):
        a = pose7_from_matrix(a)
    if a.shape != (7,):
        raise SoftposeError(
            f"a pose is a 7-vector x,y,z,qw,qx,qy,qz or a 4x4 matrix, got shape {a.shape}"
        )
    return [float(v) for v in a]


def perturbed(pose7: Sequence[float], dt: Sequence[float], omega: Sequence[float]) -> np.ndarray:
    """The pose moved to (t + dt, exp(omega) R): the theta of the renderer's gradients."""
    p = np.asarray(pose7, dtype=float)
    w = np.asarray(omega, dtype=float)
    angle = np.linalg.norm(w)
    if angle < 1e-300:
        r = np.eye(3)
    else:
        k = w / angle
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        r = np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx
    m = matrix_from_pose7(p)
    m[:3, :3] = r @ m[:3, :3]
    m[:3, 3] = m[:3, 3] + np.asarray(dt, dtype=float)
    return pose7_from_matrix(m)


# ----------------------------------------------------------------------------------------------
# Images, cameras and flags
# ----------------------------------------------------------------------------------------------


def _rgba(image: Any, what: str) -> Tuple[bytes, int, int]:
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise SoftposeError(f"{what} must be a uint8 array (0-255), got dtype {a.dtype}")
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise SoftposeError(f"{what} must be H x W x 3 or H x W x 4, got shape {a.shape}")
    if a.shape[2] == 3:
        a = np.concatenate([a, np.full(a.shape[:2] + (1,), 255, np.uint8)], axis=2)
    return np.ascontiguousarray(a).tobytes(), a.shape[1], a.shape[0]


@dataclass
class Camera:
    """A camera: intrinsics K (3x3, pixels), world_from_camera (4x4, metres) and image size."""

    K: np.ndarray
    world_from_camera: np.ndarray
    width: int
    height: int

    @staticmethod
    def load(path: PathLike) -> "Camera":
        """Reads a camera.json (README, "camera.json")."""
        d = json.loads(pathlib.Path(path).read_text())
        return Camera(np.array(d["K"]), np.array(d["world_from_camera"]), d["width"], d["height"])

    def to_json(self) -> Dict[str, Any]:
        return {
            "width": int(self.width),
            "height": int(self.height),
            "K": np.asarray(self.K, dtype=float).tolist(),
            "world_from_camera": np.asarray(self.world_from_camera, dtype=float).tolist(),
        }


class _Files:
    """Temporary files for what the Rust side reads from disk (a camera given as arrays)."""

    def __init__(self) -> None:
        self.dir = tempfile.TemporaryDirectory(prefix="softpose-")

    def camera(self, camera: Any, size: Optional[Tuple[int, int]]) -> str:
        if isinstance(camera, (str, os.PathLike)):
            return os.fspath(camera)
        if isinstance(camera, Camera):
            d = camera.to_json()
        elif isinstance(camera, dict):
            d = {k: np.asarray(v).tolist() if k in ("K", "world_from_camera") else v
                 for k, v in camera.items()}
        elif isinstance(camera, (tuple, list)) and len(camera) == 2:
            d = {"K": np.asarray(camera[0], float).tolist(),
                 "world_from_camera": np.asarray(camera[1], float).tolist()}
        else:
            raise SoftposeError(
                "camera must be a camera.json path, a softpose.Camera, a dict with K and "
                "world_from_camera, or a pair (K, world_from_camera)"
            )
        if size is not None:
            d.setdefault("width", size[0])
            d.setdefault("height", size[1])
        path = os.path.join(self.dir.name, "camera.json")
        with open(path, "w") as f:
            json.dump(d, f)
        return path

    def close(self) -> None:
        self.dir.cleanup()


def _flags(options: Dict[str, Any]) -> List[str]:
    """Keyword options as command-line flags: steps=100 -> --steps 100, force=True -> --force."""
    out: List[str] = []
    for k, v in options.items():
        if v is None or v is False:
            continue
        flag = "--" + k.replace("_", "-")
        if v is True:
            out.append(flag)
        elif isinstance(v, (list, tuple, np.ndarray)) and k in ("mesh_pose", "init", "truth"):
            out += [flag, ",".join(repr(float(x)) for x in np.ravel(v))]
        else:
            out += [flag, os.fspath(v) if isinstance(v, os.PathLike) else str(v)]
    return out


# ----------------------------------------------------------------------------------------------
# refine
# ----------------------------------------------------------------------------------------------


@dataclass
class Result:
    """What `refine` found."""

    pose: np.ndarray
    """The answer, world_from_object 4x4."""
    pose7: np.ndarray
    """The answer, x, y, z, qw, qx, qy, qz."""
    mean_l1: float
    """meanL1 of the answer's soft render against the image (0-255 scale)."""
    found: bool
    """Whether the answer explains the image (False: "no object found", not an answer)."""
    chains: np.ndarray
    """The chains' states after warm-up: chains x steps x dims, in `coordinates`' order."""
    warmup: np.ndarray
    """The warm-up states: chains x warmup x dims."""
    coordinates: List[str]
    """Names of the chains' coordinates (lying: x, y, yaw, roll)."""
    diagnostics: Dict[str, Any]
    """Bulk ESS and split R-hat per coordinate, acceptance per chain."""
    errors: Optional[Dict[str, Any]]
    """With truth=: the start's and the answer's position, rotation, ADD and ADD-S errors."""
    seconds: float
    """Wall time of the chains."""
    turn_margin: Optional[float]
    """How much better (meanL1) the polish scan's turn about the object's axis scored than the
    best turn more than 0.5 rad from it; small: the image barely tells that turn. None
    without a polish stage."""
    report: Dict[str, Any] = field(repr=False)
    """Everything, as `softpose refine` writes report.json."""


def refine(
    observed: Any,
    camera: Any = None,
    background: Any = None,
    mesh: Optional[PathLike] = None,
    sampler: str = "mala",
    truth: Any = None,
    **options: Any,
) -> Result:
    """Refines the pose of one object in `observed` (H x W x 3|4 uint8).

    camera: a camera.json path, a `Camera`, a dict with K and world_from_camera, or a pair
    (K, world_from_camera); None keeps the config's (the write-up's overhead camera).
    background: the empty scene seen by the same camera (an image array, a PNG path or
    "#rrggbb"); None renders the config's bin. mesh: a glTF or OBJ file (None: the default can).
    truth: the true pose (7-vector or 4x4) to report errors against. Every other keyword is a
    flag of `softpose refine` (steps, warmup, chains, seed, coordinates, polish, tau, init,
    proposals, mesh_pose, config, checkpoint, min_explained, ...).

    Raises SoftposeError with the CLI's message on bad input or an image without the object.
    """
    img, w, h = _rgba(observed, "observed")
    files = _Files()
    try:
        args = _flags({"sampler": sampler, "mesh": mesh, **options})
        if camera is not None:
            args += ["--camera", files.camera(camera, (w, h))]
        bg = None
        if isinstance(background, (str, os.PathLike)):
            args += ["--background", os.fspath(background)]
        elif background is not None:
            bg = _rgba(background, "background")
        t = _pose7(truth) if truth is not None else None
        report = json.loads(_softpose.refine(img, w, h, args, bg, t))
    finally:
        files.close()
    return _result(report)


def _result(report: Dict[str, Any]) -> Result:
    chains = report["chains"]
    states = lambda key: np.array([[r["x"] for r in c[key]] for c in chains], dtype=float)  # noqa: E731
    pose7 = np.asarray(report["answer"]["pose"], dtype=float)
    diagnostics = dict(report["diagnostics"])
    diagnostics["acceptance"] = [
        float(np.mean([r["accepted"] for r in c["draws"]])) if c["draws"] else 0.0 for c in chains
    ]
    return Result(
        pose=matrix_from_pose7(pose7),
        pose7=pose7,
        mean_l1=float(report["answer"]["mean_l1"]),
        found=bool(report["found"]),
        chains=states("draws"),
        warmup=states("warmup"),
        coordinates=list(report["coordinates"]),
        diagnostics=diagnostics,
        errors=report.get("errors"),
        seconds=float(report["seconds"]),
        turn_margin=report["answer"].get("turn_margin"),
        report=report,
    )


# ----------------------------------------------------------------------------------------------
# The soft renderer
# ----------------------------------------------------------------------------------------------


class SoftRenderer:
    """The soft-silhouette differentiable renderer of one object over a background.

    render(poses) gives images; loss_grad(poses) gives meanL1 against the observation and its
    gradient by theta = (dt_x, dt_y, dt_z, omega_x, omega_y, omega_z): the pose moved to
    (t + dt, exp(omega) R), world axes, per metre and per radian (see `perturbed`). Poses are
    batched: a list of 7-vectors or 4x4 matrices, or an N x 7 array. reference=True uses the f64
    CPU reference of the same model (slow; for checks).
    """

    def __init__(
        self,
        camera: Any = None,
        background: Any = None,
        mesh: Optional[PathLike] = None,
        size: Optional[Tuple[int, int]] = None,
        **options: Any,
    ) -> None:
        files = _Files()
        try:
            args = _flags({"mesh": mesh, **options})
            if size is not None:
                args += ["--size", f"{int(size[0])}x{int(size[1])}"]
            bg = None
            if background is not None:
                bg = _rgba(background, "background")
            if camera is not None:
                args += ["--camera", files.camera(camera, None if bg is None else (bg[1], bg[2]))]
            self._native = _softpose.NativeSoftRenderer(args, bg)
        finally:
            files.close()
        self.width, self.height = self._native.size()

    def set_observation(self, image: Any) -> None:
        """The image the loss compares against (camera or soft size, uint8)."""
        self._native.set_observation(*_rgba(image, "observation"))

    @staticmethod
    def _batch(poses: Any) -> List[List[float]]:
        a = np.asarray(poses, dtype=float)
        if a.shape in ((7,), (4, 4)):
            a = a[None]
        return [_pose7(p) for p in a]

    def render(self, poses: Any) -> np.ndarray:
        """N x H x W x 4 float32 renders (RGB, alpha = silhouette), in [0, 1]."""
        batch = self._batch(poses)
        data = np.frombuffer(self._native.render(batch), dtype="<f4")
        return data.reshape(len(batch), self.height, self.width, 4).copy()

    def loss(self, poses: Any, reference: bool = False) -> np.ndarray:
        """meanL1 (0-255 scale) of every pose against the observation."""
        return np.asarray(self._native.loss(self._batch(poses), reference))

    def loss_grad(self, poses: Any, reference: bool = False) -> Tuple[np.ndarray, np.ndarray]:
        """(loss: N, grad: N x 6) against the observation."""
        out = self._native.loss_grad(self._batch(poses), reference)
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])


# ----------------------------------------------------------------------------------------------
# Scenes and physics
# ----------------------------------------------------------------------------------------------


@dataclass
class Scene:
    """One generated scene: the image, the settled pose, the camera and the empty bin."""

    image: np.ndarray
    pose7: np.ndarray
    camera: Camera
    background: np.ndarray
    path: pathlib.Path


def read_image(path: PathLike) -> np.ndarray:
    """An image file (PNG, JPEG) as H x W x 4 uint8."""
    data, w, h = _softpose.read_image(os.fspath(path))
    return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 4).copy()


def generate(
    count: int = 1, seed: int = 0, out: Optional[PathLike] = None, **options: Any
) -> List[Scene]:
    """Makes `count` seeded scenes as `softpose generate` does (the same images and poses) and
    returns them; out= keeps the dataset folder (BOP layout), else it is a temporary one that
    the returned paths no longer point into. Other keywords are generate's flags (poses, roll,
    config, mesh, randomize, force, ...)."""
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="softpose-generate-")
        out = os.path.join(tmp.name, "data")
    try:
        cli(["generate", "--count", str(count), "--seed", str(seed), "--out", os.fspath(out)]
            + _flags(options))
        root = pathlib.Path(out)
        camera = Camera.load(root / "camera.json")
        background = read_image(root / "background.png")
        scenes = []
        for line in (root / "labels.jsonl").read_text().splitlines():
            label = json.loads(line)
            scenes.append(
                Scene(
                    image=read_image(root / label["image"]),
                    pose7=np.asarray(label["pose"], dtype=float),
                    camera=camera,
                    background=background,
                    path=root / label["image"],
                )
            )
        return scenes
    finally:
        if tmp is not None:
            tmp.cleanup()


def settle(pose: Any, **options: Any) -> Tuple[np.ndarray, bool]:
    """Lets physics settle a pose in the bin: (resting pose 7-vector, whether it came to rest).
    Keywords: config, mesh, mesh_pose (the scene's flags)."""
    p, asleep = _softpose.settle(_pose7(pose), _flags(options))
    return np.asarray(p), bool(asleep)


def cli(args: Sequence[str]) -> None:
    """Runs a softpose command in this process, e.g. cli(["demo", "--seed", "0"])."""
    _softpose.cli([os.fspath(a) for a in args])
