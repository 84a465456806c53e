//! Every knob of a scene in one place, with documented defaults. The defaults are the write-up's
//! stack (PyDrake manipulation-station bin and camera, YCB 005 soup can), so results compare
//! directly. Units: metres, kilograms, seconds, radians; colours are linear RGB in [0, 1].
//!
//! A config file (TOML or JSON) may set any subset of fields; the rest keep their defaults.
//! Unknown fields are rejected so typos do not pass silently.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Intrinsics};
use crate::{Error, Result};

/// A whole scene: bin, camera, lights, object, spawn, physics, soft renderer and randomisation.
/// `Default` is the write-up's scene; a config file sets any subset of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// The bin the can lies in.
    pub bin: BinConfig,
    /// The observing camera.
    pub camera: CameraConfig,
    /// Ambient and directional light, and the background colour.
    pub lights: LightConfig,
    /// The can: size, mass, contact and the mesh to render.
    pub object: ObjectConfig,
    /// Where the scene generator drops the can.
    pub spawn: SpawnConfig,
    /// Physics settling.
    pub physics: PhysicsConfig,
    /// The soft renderer of the likelihood.
    pub soft: SoftConfig,
    /// Domain randomisation of generated images (off by default).
    pub randomize: RandomizeConfig,
}

/// Domain randomisation of generated images (`generate --randomize`), so a network trained on
/// them has seen more than one look: per scene, the lights, the bin's colours, the object's
/// colour, the camera's pose and the sensor are drawn from these ranges (uniformly, from the
/// scene's own seeded stream). Labels stay world poses of the nominal scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomizeConfig {
    /// Off by default; `generate --randomize` turns it on.
    pub enabled: bool,
    /// Ambient light intensity (default [0.2, 0.7]).
    pub ambient: [f64; 2],
    /// Directional light intensity (default [0.2, 0.9]).
    pub directional: [f64; 2],
    /// Largest angle of the light's direction from straight up (default 1.0 rad).
    pub light_tilt: f64,
    /// Each channel of the floor and wall colours moves by up to this (default 0.2, linear RGB).
    pub bin_color: f64,
    /// Per-channel gain on the object's texture (default [0.7, 1.3]).
    pub object_gain: [f64; 2],
    /// Camera moved by up to this in each axis (default 0.01 m) ...
    pub camera_shift: f64,
    /// ... and turned by up to this about each axis (default 0.02 rad).
    pub camera_turn: f64,
    /// Gaussian sensor noise, standard deviation on the 0-255 scale (default [0, 6]).
    pub noise: [f64; 2],
    /// Probability of a Gaussian blur (default 0.3) and its sigma in pixels (default [0.5, 1.2]).
    pub blur_probability: f64,
    /// Range of the blur's sigma in pixels (default [0.5, 1.2]).
    pub blur_sigma: [f64; 2],
    /// Probability of a JPEG round trip (default 0.3) and its quality (default [50, 90]).
    pub jpeg_probability: f64,
    /// Range of the JPEG quality, 1-100 (default [50, 90]); the drawn value is rounded.
    pub jpeg_quality: [f64; 2],
}

impl Default for RandomizeConfig {
    fn default() -> Self {
        RandomizeConfig {
            enabled: false,
            ambient: [0.2, 0.7],
            directional: [0.2, 0.9],
            light_tilt: 1.0,
            bin_color: 0.2,
            object_gain: [0.7, 1.3],
            camera_shift: 0.01,
            camera_turn: 0.02,
            noise: [0.0, 6.0],
            blur_probability: 0.3,
            blur_sigma: [0.5, 1.2],
            jpeg_probability: 0.3,
            jpeg_quality: [50.0, 90.0],
        }
    }
}

/// The open box the can lies in. The floor's top face and the inner faces of the walls are what
/// the can touches; thicknesses only matter for rendering and to stop tunnelling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BinConfig {
    /// Height of the floor's top face (default 0.015 m).
    pub floor_top: f64,
    /// Inner walls at x = +-inner_half_x (default 0.195 m).
    pub inner_half_x: f64,
    /// Inner walls at y = +-inner_half_y (default 0.265 m).
    pub inner_half_y: f64,
    /// Wall height above the floor top (default 0.21 m).
    pub wall_height: f64,
    /// Wall thickness (default 0.02 m).
    pub wall_thickness: f64,
    /// Floor slab thickness (default 0.05 m; thick so the can cannot tunnel through it).
    pub floor_thickness: f64,
    /// Floor colour (default a light grey-blue).
    pub floor_color: [f64; 3],
    /// Wall colour (default a darker grey-blue).
    pub wall_color: [f64; 3],
}

impl Default for BinConfig {
    fn default() -> Self {
        BinConfig {
            floor_top: 0.015,
            inner_half_x: 0.195,
            inner_half_y: 0.265,
            wall_height: 0.21,
            wall_thickness: 0.02,
            floor_thickness: 0.05,
            floor_color: [0.55, 0.58, 0.62],
            wall_color: [0.35, 0.38, 0.44],
        }
    }
}

/// The observing camera. Default: the write-up's, at (0, 0, 0.65) looking straight down, image
/// right = +y world, image down = +x world, 320x240, vertical field of view pi/4
/// (fx = fy = 289.7 px), principal point at the image centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Camera centre in world coordinates (default (0, 0, 0.65) m).
    pub position: [f64; 3],
    /// World direction of image +u (right).
    pub right: [f64; 3],
    /// World direction of image +v (down).
    pub down: [f64; 3],
    /// Image width in pixels (default 320).
    pub width: u32,
    /// Image height in pixels (default 240).
    pub height: u32,
    /// Vertical field of view (rad, default pi/4): gives whichever of `fx` and `fy` is not given.
    pub fov_y: f64,
    /// Optional explicit intrinsics in pixels; each overrides the value derived from `fov_y`.
    pub fx: Option<f64>,
    /// Vertical focal length in pixels (default derived from `fov_y`).
    pub fy: Option<f64>,
    /// Horizontal coordinate of the principal point in pixels (default `width / 2`).
    pub cx: Option<f64>,
    /// Vertical coordinate of the principal point in pixels (default `height / 2`).
    pub cy: Option<f64>,
    /// Depth range of the raster renderer (default 0.05 m to 2 m).
    pub near: f64,
    /// Far end of the depth range in metres (default 2); must exceed `near`.
    pub far: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            position: [0.0, 0.0, 0.65],
            right: [0.0, 1.0, 0.0],
            down: [1.0, 0.0, 0.0],
            width: 320,
            height: 240,
            fov_y: std::f64::consts::FRAC_PI_4,
            fx: None,
            fy: None,
            cx: None,
            cy: None,
            near: 0.05,
            far: 2.0,
        }
    }
}

/// Ambient plus one directional light (Lambertian shading).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LightConfig {
    /// Ambient intensity (default 0.45).
    pub ambient: f64,
    /// Directional intensity (default 0.6).
    pub directional: f64,
    /// World direction *towards* the light (default from above, slightly off-axis so the can's
    /// curved side is shaded).
    pub direction: [f64; 3],
    /// Colour outside the bin, where the camera sees no geometry (default black).
    pub background: [f64; 3],
}

impl Default for LightConfig {
    fn default() -> Self {
        LightConfig {
            ambient: 0.45,
            directional: 0.6,
            direction: [0.3, -0.4, 1.0],
            background: [0.0, 0.0, 0.0],
        }
    }
}

/// The object. Default: the YCB 005 tomato soup can's size and mass, rendered with the embedded
/// look-alike asset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectConfig {
    /// Cylinder radius for physics (default 0.0339 m).
    pub radius: f64,
    /// Cylinder height for physics (default 0.1013 m).
    pub height: f64,
    /// Mass (default 0.349 kg).
    pub mass: f64,
    /// Coulomb friction (default 0.6).
    pub friction: f64,
    /// Restitution (default 0: no bounce).
    pub restitution: f64,
    /// Mesh to render (glTF or OBJ with a PNG texture); `None` uses the embedded default can.
    /// A relative path in a config file is relative to that file's folder.
    pub mesh: Option<PathBuf>,
    /// Pose of the mesh in the object frame `[x, y, z, qw, qx, qy, qz]`, for meshes whose axis is
    /// not +z or whose centre is not the origin; `None` is the identity.
    pub mesh_pose: Option<crate::Pose>,
}

impl Default for ObjectConfig {
    fn default() -> Self {
        ObjectConfig {
            radius: 0.0339,
            height: 0.1013,
            mass: 0.349,
            friction: 0.6,
            restitution: 0.0,
            mesh: None,
            mesh_pose: None,
        }
    }
}

/// Where the scene generator drops the can: uniform x, y in the given ranges, uniform yaw in
/// [0, 2 pi) and (by default) uniform roll, lying on its side, its lowest point `drop_height`
/// above the floor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpawnConfig {
    /// Default [-0.12, 0.05] m (the write-up's).
    pub x_range: [f64; 2],
    /// Default [-0.20, 0.20] m (the write-up's).
    pub y_range: [f64; 2],
    /// Default 0.01 m.
    pub drop_height: f64,
    /// `lying` (default, the write-up's: on its side at a random yaw) or `full`: a uniform
    /// random orientation, dropped anywhere over the floor where it clears the walls, so that
    /// it may come to rest on its side, upright on either end, or leaning against a wall.
    pub orientation: SpawnOrientation,
    /// Roll of a lying can about its own axis: `uniform` (default; a can on its side rests at
    /// any roll) or `fixed` (roll 0, the write-up's scenes). Full-orientation scenes ignore it.
    pub roll: SpawnRoll,
}

/// How the generator picks a lying can's roll about its own axis (`spawn.roll`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpawnRoll {
    /// Uniform in [0, 2 pi): a can on its side rests at any roll (default).
    #[default]
    Uniform,
    /// Roll 0, as in the write-up's scenes.
    Fixed,
}

/// How the generator orients the dropped can (`spawn.orientation`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpawnOrientation {
    /// On its side at a uniform random yaw (default, the write-up's).
    #[default]
    Lying,
    /// A uniform random orientation, dropped where it clears the walls: it may rest on its side,
    /// upright on either end, or leaning against a wall.
    Full,
}

impl Default for SpawnConfig {
    fn default() -> Self {
        SpawnConfig {
            x_range: [-0.12, 0.05],
            y_range: [-0.20, 0.20],
            drop_height: 0.01,
            orientation: SpawnOrientation::Lying,
            roll: SpawnRoll::Uniform,
        }
    }
}

/// Physics settling (rapier3d).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Time step (default 1/240 s).
    pub dt: f64,
    /// Simulated time per settle (default 1 s, the write-up's).
    pub duration: f64,
    /// Stop early once the can sleeps (default true; a resting can does not move again).
    pub stop_when_asleep: bool,
    /// Gravity along -z (default 9.81 m/s^2).
    pub gravity: f64,
    /// Continuous collision detection on the can (default true).
    pub ccd: bool,
    /// Solver iterations per step (default 4, rapier's).
    pub solver_iterations: usize,
    /// Angular damping of the can (1/s; default 0): stands in for rolling resistance. A lying
    /// cylinder is in neutral equilibrium, and rapier's contact lets one placed at rest roll
    /// (measured: 0.3-13 mm before it sleeps).
    pub angular_damping: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            dt: 1.0 / 240.0,
            duration: 1.0,
            stop_when_asleep: true,
            gravity: 9.81,
            ccd: true,
            solver_iterations: 4,
            angular_damping: 0.0,
        }
    }
}

/// The soft-silhouette differentiable renderer (the likelihood's renderer).
///
/// Units: `sigma` is in squared pixels of the soft image; `gamma` and `background_depth` are in
/// normalised depth, zn = (far - z) / (far - near), 1 at the near plane and 0 at the far plane.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoftConfig {
    /// Soft image size (default 160x120, half the camera's: the observation is box-filtered down).
    pub width: u32,
    /// Soft image height in pixels (default 120).
    pub height: u32,
    /// Edge sharpness: D = sigmoid(+-d^2 / sigma), d the pixel's distance to a triangle in pixels
    /// (default 0.5 px^2).
    pub sigma: f64,
    /// Depth-softmax temperature (default 1e-4, SoftRas's: the can's front and back, up to 0.035
    /// apart in normalised depth, differ by up to e^350 in weight). The gradient's jumps where
    /// interpolated depth has a kink grow like 1/gamma; 1e-3 is smoother and still separates
    /// front from back (e^35).
    pub gamma: f64,
    /// Exponent of the coverage in the colour blend's weights D^k exp(z / gamma) (default 30;
    /// SoftRas uses 1). With k = 1 a triangle that barely reaches a pixel but lies a little
    /// nearer the camera outweighs the triangle that covers it, so colours bleed inwards from
    /// curved silhouettes and jump where triangles leave the cut-off. k = 30 keeps the blend on
    /// covering triangles (a triangle at the cut-off loses to one up to gamma * k * 9.2 = 2.8 %
    /// of the depth range, 54 mm by default, behind it) while the silhouette A keeps the soft edge.
    pub coverage_exponent: f64,
    /// Depth of the background term in the softmax (default 1e-3, just in front of the far plane).
    pub background_depth: f64,
    /// A triangle is ignored at a pixel where its coverage D falls below this (default 1e-4);
    /// this sets the binning cut-off distance sqrt(sigma * ln((1 - p) / p)).
    pub cutoff_probability: f64,
    /// Mip level of the texture the soft renderer samples (bilinear); `None` picks the level whose
    /// texels best match the soft image's pixels.
    pub texture_level: Option<u32>,
    /// With `texture_level` unset, each triangle samples the level that suits its own texels
    /// (default false: one level for the whole mesh, the one that suits most of its area). A
    /// can's lid has fewer texels per metre than its label, and the label's level blurs away the
    /// lid's tab, the mark of an upright can's heading; the polish stage, at the camera's size,
    /// turns this on.
    pub per_triangle_mips: bool,
    /// Each pixel samples the mip levels its triangle's texture takes on screen there, blended
    /// (trilinear), as a GPU rasteriser picks them: a can's label seen edge-on at its rim is
    /// filtered as the camera filters it (default false). The level follows the pose, so this
    /// model is for forward renders and losses only: a gradient is refused. The polish stage's
    /// turn scan uses it (`texture_level` unset).
    pub view_mips: bool,
    /// Meshes with more triangles are simplified for the soft renderer by vertex clustering to at
    /// most this many (default 1000; 0 = never). The soft renderer's cost grows with the
    /// triangles that reach each pixel, and a 16k-triangle scan puts hundreds of sub-pixel
    /// triangles on every pixel of a 128x128 likelihood image. The camera renderer keeps the
    /// full mesh.
    pub max_triangles: usize,
}

impl Default for SoftConfig {
    fn default() -> Self {
        SoftConfig {
            width: 160,
            height: 120,
            sigma: 0.5,
            gamma: 1e-4,
            coverage_exponent: 30.0,
            background_depth: 1e-3,
            cutoff_probability: 1e-4,
            texture_level: None,
            per_triangle_mips: false,
            view_mips: false,
            max_triangles: 1000,
        }
    }
}

impl SoftConfig {
    /// Distance in pixels beyond which a triangle's coverage is below `cutoff_probability`.
    pub fn cutoff_distance(&self) -> f64 {
        let p = self.cutoff_probability;
        (self.sigma * ((1.0 - p) / p).ln()).sqrt()
    }

    /// Checks the size (1 to 4096 pixels a side), that sigma, gamma and the coverage exponent are
    /// positive, the background depth finite and the cut-off probability in (0, 0.5).
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 4096 || self.height > 4096 {
            return Err(Error::Config(format!(
                "soft.width and soft.height must be in 1..=4096, got {}x{}",
                self.width, self.height
            )));
        }
        positive("soft.sigma", self.sigma)?;
        positive("soft.gamma", self.gamma)?;
        positive("soft.coverage_exponent", self.coverage_exponent)?;
        finite("soft.background_depth", &[self.background_depth])?;
        if !(self.cutoff_probability > 0.0 && self.cutoff_probability < 0.5) {
            return Err(Error::Config(format!(
                "soft.cutoff_probability must be in (0, 0.5), got {}",
                self.cutoff_probability
            )));
        }
        Ok(())
    }
}

/// What [`RandomizeConfig::draw`] chose for one scene besides its scene config.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SensorDraw {
    /// Per-channel gain on the object's texture.
    pub object_gain: [f64; 3],
    /// Standard deviation of the Gaussian sensor noise, on the 0-255 scale.
    pub noise: f64,
    /// Sigma in pixels of the Gaussian blur, or `None` for no blur.
    pub blur: Option<f64>,
    /// Quality (1-100) of the JPEG round trip, or `None` for none.
    pub jpeg: Option<u8>,
}

impl RandomizeConfig {
    /// One scene's look: `base` with its lights, bin colours and camera pose drawn from the
    /// ranges, and the object gain and sensor effects to apply.
    pub fn draw(&self, base: &SceneConfig, rng: &mut impl rand::Rng) -> (SceneConfig, SensorDraw) {
        let mut u = |r: [f64; 2]| {
            if r[1] > r[0] {
                rng.random_range(r[0]..=r[1])
            } else {
                r[0]
            }
        };
        let mut cfg = base.clone();
        cfg.lights.ambient = u(self.ambient);
        cfg.lights.directional = u(self.directional);
        let tilt = u([0.0, self.light_tilt]);
        let heading = u([0.0, std::f64::consts::TAU]);
        cfg.lights.direction = [
            tilt.sin() * heading.cos(),
            tilt.sin() * heading.sin(),
            tilt.cos(),
        ];
        let c = self.bin_color;
        for col in [&mut cfg.bin.floor_color, &mut cfg.bin.wall_color] {
            for v in col.iter_mut() {
                *v = (*v + u([-c, c])).clamp(0.0, 1.0);
            }
        }
        let (sh, tu) = (self.camera_shift, self.camera_turn);
        let shift = Vector3::new(u([-sh, sh]), u([-sh, sh]), u([-sh, sh]));
        let turn = nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(
            u([-tu, tu]),
            u([-tu, tu]),
            u([-tu, tu]),
        ));
        let cam = &mut cfg.camera;
        cam.position = (Vector3::from(cam.position) + shift).into();
        cam.right = (turn * Vector3::from(cam.right)).into();
        cam.down = (turn * Vector3::from(cam.down)).into();
        let object_gain = [
            u(self.object_gain),
            u(self.object_gain),
            u(self.object_gain),
        ];
        let noise = u(self.noise);
        let blur = (u([0.0, 1.0]) < self.blur_probability).then(|| u(self.blur_sigma));
        let jpeg =
            (u([0.0, 1.0]) < self.jpeg_probability).then(|| u(self.jpeg_quality).round() as u8);
        (
            cfg,
            SensorDraw {
                object_gain,
                noise,
                blur,
                jpeg,
            },
        )
    }

    /// Checks that the ranges are ordered and >= 0, the JPEG quality lies in [1, 100], the
    /// probabilities in [0, 1] and the other amounts are >= 0.
    pub fn validate(&self) -> Result<()> {
        for (name, r) in [
            ("randomize.ambient", self.ambient),
            ("randomize.directional", self.directional),
            ("randomize.object_gain", self.object_gain),
            ("randomize.noise", self.noise),
            ("randomize.blur_sigma", self.blur_sigma),
            ("randomize.jpeg_quality", self.jpeg_quality),
        ] {
            finite(name, &r)?;
            if r[0] > r[1] || r[0] < 0.0 {
                return Err(Error::Config(format!(
                    "{name} = {r:?} must be an ordered range of numbers >= 0"
                )));
            }
        }
        if self.jpeg_quality[0] < 1.0 || self.jpeg_quality[1] > 100.0 {
            return Err(Error::Config(format!(
                "randomize.jpeg_quality = {:?} must lie in [1, 100]",
                self.jpeg_quality
            )));
        }
        for (name, p) in [
            ("randomize.blur_probability", self.blur_probability),
            ("randomize.jpeg_probability", self.jpeg_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(Error::Config(format!("{name} must be in [0, 1], got {p}")));
            }
        }
        for (name, v) in [
            ("randomize.light_tilt", self.light_tilt),
            ("randomize.bin_color", self.bin_color),
            ("randomize.camera_shift", self.camera_shift),
            ("randomize.camera_turn", self.camera_turn),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!("{name} must be >= 0, got {v}")));
            }
        }
        Ok(())
    }
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "{name} must be a positive number, got {v}"
        )))
    }
}

fn finite<const N: usize>(name: &str, v: &[f64; N]) -> Result<()> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(Error::Config(format!("{name} must be finite, got {v:?}")))
    }
}

impl SceneConfig {
    /// Reads a `.toml` or `.json` file; fields not given keep their defaults.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::files::read_text(path)?;
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let mut cfg: SceneConfig = match ext {
            "toml" => toml::from_str(&text)
                .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?,
            "json" => serde_json::from_str(&text)
                .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?,
            _ => {
                return Err(Error::Config(format!(
                    "{}: unknown config format; use a .toml or .json file",
                    path.display()
                )));
            }
        };
        cfg.validate()
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        if let (Some(mesh), Some(dir)) = (&cfg.object.mesh, path.parent())
            && mesh.is_relative()
        {
            cfg.object.mesh = Some(dir.join(mesh));
        }
        Ok(cfg)
    }

    /// Checks every section; the first problem is an [`Error::Config`] naming the field (e.g.
    /// `object.mass`), its value and what is allowed.
    pub fn validate(&self) -> Result<()> {
        let b = &self.bin;
        finite("bin.floor_top", &[b.floor_top])?;
        positive("bin.inner_half_x", b.inner_half_x)?;
        positive("bin.inner_half_y", b.inner_half_y)?;
        positive("bin.wall_height", b.wall_height)?;
        positive("bin.wall_thickness", b.wall_thickness)?;
        positive("bin.floor_thickness", b.floor_thickness)?;
        let o = &self.object;
        positive("object.radius", o.radius)?;
        positive("object.height", o.height)?;
        positive("object.mass", o.mass)?;
        if !(o.friction.is_finite() && o.friction >= 0.0) {
            return Err(Error::Config(format!(
                "object.friction must be >= 0, got {}",
                o.friction
            )));
        }
        if !(0.0..=1.0).contains(&o.restitution) {
            return Err(Error::Config(format!(
                "object.restitution must be in [0, 1], got {}",
                o.restitution
            )));
        }
        let p = &self.physics;
        positive("physics.dt", p.dt)?;
        positive("physics.duration", p.duration)?;
        positive("physics.gravity", p.gravity)?;
        if !(p.angular_damping.is_finite() && p.angular_damping >= 0.0) {
            return Err(Error::Config(format!(
                "physics.angular_damping must be >= 0, got {}",
                p.angular_damping
            )));
        }
        if p.solver_iterations == 0 || p.solver_iterations > 100 {
            return Err(Error::Config(format!(
                "physics.solver_iterations must be in 1..=100 (default 4), got {}",
                p.solver_iterations
            )));
        }
        // A can falls 1 cm in 45 ms: longer steps let contacts miss and a floating can count as
        // settled.
        if p.dt > 0.02 {
            return Err(Error::Config(format!(
                "physics.dt must be at most 0.02 s (default 1/240), got {}",
                p.dt
            )));
        }
        if p.duration > 60.0 || p.duration / p.dt > 100_000.0 {
            return Err(Error::Config(format!(
                "physics.duration must be at most 60 s and 100,000 steps of physics.dt \
                 (default 1 s), got {} s at dt {}",
                p.duration, p.dt
            )));
        }
        let c = &self.camera;
        finite("camera.position", &c.position)?;
        finite("camera.right", &c.right)?;
        finite("camera.down", &c.down)?;
        positive("camera.fov_y", c.fov_y)?;
        if c.fov_y >= std::f64::consts::PI {
            return Err(Error::Config(format!(
                "camera.fov_y must be below pi, got {}",
                c.fov_y
            )));
        }
        positive("camera.near", c.near)?;
        // Written so that a NaN fails too.
        if c.far.partial_cmp(&c.near) != Some(std::cmp::Ordering::Greater) {
            return Err(Error::Config(format!(
                "camera.far ({}) must exceed camera.near ({})",
                c.far, c.near
            )));
        }
        self.camera()?;
        let l = &self.lights;
        finite("lights.direction", &l.direction)?;
        if l.ambient < 0.0 || l.directional < 0.0 {
            return Err(Error::Config(
                "lights.ambient and lights.directional must be >= 0".into(),
            ));
        }
        let s = &self.spawn;
        for (name, r, half) in [
            ("spawn.x_range", s.x_range, b.inner_half_x),
            ("spawn.y_range", s.y_range, b.inner_half_y),
        ] {
            finite(name, &r)?;
            // A lying can reaches half its height from its centre in any horizontal direction.
            let clear = half - 0.5 * o.height.hypot(2.0 * o.radius);
            if r[0] > r[1] || r[0] < -clear || r[1] > clear {
                return Err(Error::Config(format!(
                    "{name} = {r:?} must be an ordered range inside the bin, clear of the walls \
                     by the can's half-diagonal: within [{:.4}, {:.4}]",
                    -clear, clear
                )));
            }
        }
        self.soft.validate()?;
        if !(s.drop_height.is_finite() && s.drop_height >= 0.0) {
            return Err(Error::Config(format!(
                "spawn.drop_height must be >= 0, got {}",
                s.drop_height
            )));
        }
        self.randomize.validate()?;
        Ok(())
    }

    /// The observing camera.
    pub fn camera(&self) -> Result<Camera> {
        let c = &self.camera;
        let base = Intrinsics::from_fov_y(c.width, c.height, c.fov_y);
        let k = Intrinsics {
            fx: c.fx.unwrap_or(base.fx),
            fy: c.fy.unwrap_or(base.fy),
            cx: c.cx.unwrap_or(base.cx),
            cy: c.cy.unwrap_or(base.cy),
            ..base
        };
        Camera::looking(
            k,
            Vector3::from(c.position),
            Vector3::from(c.right),
            Vector3::from(c.down),
        )
    }

    /// Height of a lying can's centre when it rests on the floor.
    pub fn resting_height(&self) -> f64 {
        self.bin.floor_top + self.object.radius
    }

    /// Whether a world point (the can's centre) is inside the bin's inner volume.
    pub fn inside_bin(&self, p: &Vector3<f64>) -> bool {
        let b = &self.bin;
        p.x.abs() < b.inner_half_x
            && p.y.abs() < b.inner_half_y
            && p.z > b.floor_top
            && p.z < b.floor_top + b.wall_height
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Randomised looks stay inside their ranges, vary, and repeat for the same seed.
    #[test]
    fn randomized_looks_are_seeded_and_in_range() {
        let base = SceneConfig::default();
        let r = RandomizeConfig::default();
        let draw = |i| r.draw(&base, &mut crate::rng::seeded(3, i));
        let (a, sa) = draw(0);
        let (b, sb) = draw(0);
        assert_eq!((&a, sa), (&b, sb));
        let (c, _) = draw(1);
        assert_ne!(a.lights, c.lights);
        for i in 0..50 {
            let (cfg, s) = draw(i);
            cfg.validate().unwrap();
            let l = &cfg.lights;
            assert!((r.ambient[0]..=r.ambient[1]).contains(&l.ambient));
            assert!((r.directional[0]..=r.directional[1]).contains(&l.directional));
            assert!(
                l.direction[2] >= r.light_tilt.cos() - 1e-12,
                "{:?}",
                l.direction
            );
            for k in 0..3 {
                assert!((cfg.camera.position[k] - base.camera.position[k]).abs() <= r.camera_shift);
                assert!(
                    (cfg.bin.floor_color[k] - base.bin.floor_color[k]).abs() <= r.bin_color + 1e-12
                );
                assert!((r.object_gain[0]..=r.object_gain[1]).contains(&s.object_gain[k]));
            }
            assert!((r.noise[0]..=r.noise[1]).contains(&s.noise));
            assert!(s.jpeg.is_none_or(|q| (50..=90).contains(&q)));
        }
        let mut bad = r.clone();
        bad.blur_probability = 2.0;
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("blur_probability")
        );
    }

    #[test]
    fn defaults_are_valid_and_the_write_ups() {
        let c = SceneConfig::default();
        c.validate().unwrap();
        let cam = c.camera().unwrap();
        assert!((cam.intrinsics.fx - 289.7).abs() < 0.05);
        assert_eq!((cam.intrinsics.width, cam.intrinsics.height), (320, 240));
        assert!((c.resting_height() - 0.0489).abs() < 1e-12);
    }

    #[test]
    fn partial_toml_keeps_defaults_and_rejects_typos() {
        let dir = std::env::temp_dir().join(format!("softpose-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.toml");
        std::fs::write(&p, "[camera]\nwidth = 160\nheight = 120\n").unwrap();
        let c = SceneConfig::load(&p).unwrap();
        assert_eq!(c.camera.width, 160);
        assert_eq!(c.bin, BinConfig::default());

        std::fs::write(&p, "[camera]\nwidht = 160\n").unwrap();
        let e = SceneConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("widht"), "{e}");

        std::fs::write(&p, "[object]\nmass = -1.0\n").unwrap();
        let e = SceneConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("object.mass"), "{e}");

        let j = dir.join("b.json");
        std::fs::write(&j, r#"{"spawn": {"x_range": [-0.5, 0.0]}}"#).unwrap();
        let e = SceneConfig::load(&j).unwrap_err().to_string();
        assert!(e.contains("spawn.x_range"), "{e}");

        let y = dir.join("c.yaml");
        std::fs::write(&y, "").unwrap();
        assert!(
            SceneConfig::load(&y)
                .unwrap_err()
                .to_string()
                .contains(".toml")
        );
        std::fs::remove_dir_all(dir).ok();
    }
}
