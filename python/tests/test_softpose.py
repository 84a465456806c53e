"""The Python package against the CLI and against finite differences (run by .ci/run)."""

import json
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import softpose

QUICK = dict(steps=8, warmup=4, polish=0)


def softpose_binary():
    """The CLI built beside this package (SOFTPOSE_BIN, or the cargo target folder's)."""
    path = os.environ.get("SOFTPOSE_BIN")
    if not path:
        target = os.environ.get("CARGO_TARGET_DIR") or str(
            pathlib.Path(__file__).resolve().parents[2] / "target"
        )
        path = os.path.join(target, "debug", "softpose")
    if not os.path.exists(path):
        if os.environ.get("SOFTPOSE_REQUIRE_CLI"):
            pytest.fail(f"no softpose binary at {path} (build it with cargo build -p softpose-cli)")
        pytest.skip(f"no softpose binary at {path}")
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "data"
    scenes = softpose.generate(count=2, seed=21, out=out)
    return out, scenes


def test_generate_gives_the_cli_s_scenes(data, tmp_path):
    out, scenes = data
    assert len(scenes) == 2
    s = scenes[0]
    assert s.image.shape == (240, 320, 4) and s.image.dtype == np.uint8
    labels = [json.loads(l) for l in (out / "labels.jsonl").read_text().splitlines()]
    np.testing.assert_array_equal(s.pose7, labels[0]["pose"])
    # The CLI, same seed: the same image bytes.
    cli_out = tmp_path / "cli"
    subprocess.run(
        [softpose_binary(), "generate", "--count", "2", "--seed", "21", "--out", str(cli_out)],
        check=True,
        capture_output=True,
    )
    np.testing.assert_array_equal(softpose.read_image(cli_out / "rgb" / "000001.png"), scenes[1].image)


def test_refine_matches_the_cli_for_the_same_seed(data, tmp_path):
    out, scenes = data
    s = scenes[0]
    result = softpose.refine(
        s.image, s.camera, background=s.background, sampler="mala", seed=3, truth=s.pose7, **QUICK
    )
    assert result.found
    assert result.chains.shape == (2, 8, 4) and result.warmup.shape == (2, 4, 4)
    assert result.coordinates == ["x", "y", "yaw", "roll"]
    assert result.pose.shape == (4, 4)
    np.testing.assert_allclose(softpose.pose7_from_matrix(result.pose), result.pose7, atol=1e-12)
    assert result.errors["answer"]["position"] < 0.01
    assert len(result.diagnostics["bulk_ess"]) == 4 and len(result.diagnostics["acceptance"]) == 2

    cli_out = tmp_path / "refine"
    subprocess.run(
        [
            softpose_binary(), "refine",
            "--observed", str(s.path), "--camera", str(out / "camera.json"),
            "--background", str(out / "background.png"),
            "--sampler", "mala", "--seed", "3", "--steps", "8", "--warmup", "4", "--polish", "0",
            "--out", str(cli_out),
        ],
        check=True,
        capture_output=True,
    )
    report = json.loads((cli_out / "report.json").read_text())
    np.testing.assert_array_equal(result.pose7, report["answer"]["pose"])
    assert result.mean_l1 == report["answer"]["mean_l1"]
    # No polish stage, no turn scan: no margin.
    assert result.turn_margin is None and report["answer"]["turn_margin"] is None
    # The camera as a pair of arrays, or as the file: the same answer.
    for camera in [(s.camera.K, s.camera.world_from_camera), out / "camera.json"]:
        again = softpose.refine(
            s.image, camera, background=s.background, sampler="mala", seed=3, **QUICK
        )
        np.testing.assert_array_equal(again.pose7, result.pose7)
    # Another seed, another chain.
    other = softpose.refine(s.image, s.camera, background=s.background, seed=4, **QUICK)
    assert not np.array_equal(other.chains, result.chains)


def test_loss_grad_matches_finite_differences(data):
    _, scenes = data
    s = scenes[0]
    r = softpose.SoftRenderer(camera=s.camera, background=s.background, size=(80, 60))
    assert (r.width, r.height) == (80, 60)
    r.set_observation(s.image)
    # Off the truth, so the loss has a slope in every direction.
    pose = softpose.perturbed(s.pose7, [0.004, -0.003, 0.002], [0.03, -0.02, 0.05])
    loss, grad = r.loss_grad([pose, s.pose7])
    assert loss.shape == (2,) and grad.shape == (2, 6)
    assert loss[0] > loss[1]
    ref_loss, ref_grad = r.loss_grad([pose], reference=True)
    np.testing.assert_allclose(loss[0], ref_loss[0], rtol=1e-3)
    # Central differences of the f64 reference loss.
    h = 1e-6
    fd = np.zeros(6)
    for i in range(6):
        dt, om = np.zeros(3), np.zeros(3)
        (dt if i < 3 else om)[i % 3] = h
        plus = r.loss([softpose.perturbed(pose, dt, om)], reference=True)[0]
        minus = r.loss([softpose.perturbed(pose, -dt, -om)], reference=True)[0]
        fd[i] = (plus - minus) / (2 * h)
    scale = np.abs(fd).max()
    assert scale > 1.0, fd
    np.testing.assert_allclose(ref_grad[0], fd, rtol=0.02, atol=0.01 * scale)
    np.testing.assert_allclose(grad[0], fd, rtol=0.05, atol=0.02 * scale)
    # A wrong gradient would fail: its sign flipped is far off.
    assert np.abs(-grad[0] - fd).max() > 0.1 * scale

    images = r.render([pose, s.pose7])
    assert images.shape == (2, 60, 80, 4) and images.dtype == np.float32
    assert 0.0 <= images.min() and images.max() <= 1.0
    assert images[0, ..., 3].sum() > 50  # the can's silhouette


def test_settle_rests_the_can_on_the_floor():
    pose, asleep = softpose.settle([0.0, 0.0, 0.15, 1.0, 0.0, 0.0, 0.0])
    assert asleep
    # Upright from 15 cm: it stands on its end, half its height above the floor's top.
    assert abs(pose[2] - (0.015 + 0.1013 / 2)) < 0.003, pose


def test_errors_are_python_exceptions_with_the_cli_s_messages(data):
    _, scenes = data
    s = scenes[0]
    with pytest.raises(softpose.SoftposeError, match="--steps"):
        softpose.refine(s.image, s.camera, steps=-1)
    with pytest.raises(softpose.SoftposeError, match="uint8"):
        softpose.refine(s.image.astype(float), s.camera)
    with pytest.raises(softpose.SoftposeError, match="is 32x24 but the camera is 320x240"):
        softpose.refine(s.image[:24, :32], s.camera.to_json() | {"width": 320, "height": 240})
    with pytest.raises(softpose.SoftposeError, match="outside the bin"):
        softpose.settle([5.0, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0])
    # An empty bin is not an answer.
    with pytest.raises(softpose.SoftposeError):
        softpose.refine(s.background, s.camera, background=s.background, **QUICK)
    with pytest.raises(softpose.SoftposeError, match="unexpected argument"):
        softpose.refine(s.image, s.camera, no_such_flag=1)
