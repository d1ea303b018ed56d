//! Physical constants and unit conversions used across the pipeline.

/// Speed of light in vacuum, m/s (the paper keeps c constant).
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;
/// Standard gravity, m/s^2.
pub const GRAVITY_MPS2: f64 = 9.806_65;
/// One DW1000 time unit (1 / (128 * 499.2 MHz)), s: about 15.65 ps.
pub const DW1000_TICK_S: f64 = 1.0 / (128.0 * 499.2e6);

/// Degrees to radians.
pub fn deg_to_rad(deg: f64) -> f64 {
    deg.to_radians()
}
