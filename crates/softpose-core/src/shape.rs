//! Collision shapes: what physics simulates of an object (its rendered mesh is separate).

/// A convex shape centred on its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box with these full side lengths (m) along its frame's x, y and z.
    Box([f64; 3]),
    /// A cylinder along its frame's z: radius and full length (m).
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Full length (m).
        length: f64,
    },
    /// A sphere of this radius (m).
    Sphere(f64),
}

impl Shape {
    /// Its volume (m^3).
    pub fn volume(&self) -> f64 {
        match *self {
            Shape::Box([x, y, z]) => x * y * z,
            Shape::Cylinder { radius, length } => std::f64::consts::PI * radius * radius * length,
            Shape::Sphere(r) => 4.0 / 3.0 * std::f64::consts::PI * r * r * r,
        }
    }

    /// Radius (m) of the smallest sphere about its centre that holds it.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Shape::Box([x, y, z]) => 0.5 * (x * x + y * y + z * z).sqrt(),
            Shape::Cylinder { radius, length } => radius.hypot(0.5 * length),
            Shape::Sphere(r) => r,
        }
    }

    /// Whether every dimension is a finite number of at least `min` metres.
    pub fn at_least(&self, min: f64) -> bool {
        let ok = |v: f64| v.is_finite() && v >= min;
        match *self {
            Shape::Box(s) => s.iter().all(|v| ok(*v)),
            Shape::Cylinder { radius, length } => ok(radius) && ok(length),
            Shape::Sphere(r) => ok(r),
        }
    }
}
