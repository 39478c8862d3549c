//! The video stand-in: a small image from the vehicle's camera, made by casting one ray per pixel
//! into the physics scene and colouring by object (panel yellow, valve red, arm orange, seabed
//! sand) with Lambert shading and the blue-green haze of turbid water, encoded as PNG.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::sim::Simulation;
use crate::world::{TAG_ARM, TAG_PANEL, TAG_SEABED, TAG_VALVE, TAG_VEHICLE};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraConfig {
    pub width: u32,
    pub height: u32,
    /// Horizontal field of view (degrees).
    pub fov_deg: f64,
    /// Frames per second of vehicle time.
    pub rate_hz: f64,
    /// Farthest distance rendered (m); beyond it is open water.
    pub range_m: f64,
    /// Attenuation length of the water (m): contrast falls by 1/e over this distance.
    pub visibility_m: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        // 160 x 120 at 2 Hz: a few kB per PNG frame, the order of a low-rate ROV video feed over a
        // narrow satellite link.
        Self {
            width: 160,
            height: 120,
            fov_deg: 70.0,
            rate_hz: 2.0,
            range_m: 15.0,
            visibility_m: 6.0,
        }
    }
}

/// A camera setting out of its range.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraConfigError {
    #[error("camera size must be within 1x1..=1920x1080, got {width}x{height}")]
    Size { width: u32, height: u32 },
    #[error("camera fov_deg must be within 1..170, got {0}")]
    FieldOfView(f64),
    #[error("camera rate_hz must be within (0, 60], got {0}")]
    Rate(f64),
    #[error("camera range_m and visibility_m must be positive")]
    Range { range_m: f64, visibility_m: f64 },
}

impl CameraConfig {
    pub fn validate(&self) -> Result<(), CameraConfigError> {
        if self.width == 0 || self.height == 0 || self.width > 1920 || self.height > 1080 {
            return Err(CameraConfigError::Size {
                width: self.width,
                height: self.height,
            });
        }
        if !(self.fov_deg > 1.0 && self.fov_deg < 170.0) {
            return Err(CameraConfigError::FieldOfView(self.fov_deg));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= 60.0) {
            return Err(CameraConfigError::Rate(self.rate_hz));
        }
        if !(self.range_m > 0.0 && self.visibility_m > 0.0) {
            return Err(CameraConfigError::Range {
                range_m: self.range_m,
                visibility_m: self.visibility_m,
            });
        }
        Ok(())
    }
}

/// An RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

fn base_colour(tag: u128) -> [f64; 3] {
    match tag {
        TAG_PANEL => [0.85, 0.75, 0.25],
        TAG_VALVE => [0.9, 0.15, 0.1],
        TAG_SEABED => [0.55, 0.5, 0.4],
        TAG_VEHICLE => [0.9, 0.9, 0.9],
        t if t >= TAG_ARM => [0.95, 0.5, 0.1],
        _ => [0.5, 0.5, 0.5],
    }
}

/// Renders the camera image at the vehicle's current pose.
pub fn render(sim: &Simulation, cfg: &CameraConfig) -> Image {
    let profile = &sim.config().profile;
    let body = sim.vehicle_isometry();
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -profile.camera_tilt_rad);
    let cam_rot = body.rotation * tilt;
    let origin = body * Point3::from(Vector3::from(profile.camera_position_m));
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    let half = (cfg.fov_deg.to_radians() * 0.5).tan();
    let aspect = cfg.height as f64 / cfg.width as f64;
    let water_top = [0.05, 0.25, 0.32];
    let water_bottom = [0.01, 0.08, 0.12];
    let mut rgb = vec![0u8; w * h * 3];
    for row in 0..h {
        for col in 0..w {
            let sx = (2.0 * (col as f64 + 0.5) / w as f64 - 1.0) * half;
            let sy = (2.0 * (row as f64 + 0.5) / h as f64 - 1.0) * half * aspect;
            // Camera frame: x forward, y right, z down (the body convention).
            let dir = (cam_rot * Vector3::new(1.0, sx, sy)).normalize();
            // Background: lighter towards the surface (world -z).
            let up = (-dir.z * 0.5 + 0.5).clamp(0.0, 1.0);
            let water: [f64; 3] =
                std::array::from_fn(|k| water_bottom[k] + (water_top[k] - water_bottom[k]) * up);
            let colour = match sim.cast_ray(&origin, &dir, cfg.range_m) {
                None => water,
                Some((tag, dist, normal)) => {
                    let lambert = 0.35 + 0.65 * (-normal.dot(&dir)).max(0.0);
                    let haze = (-dist / cfg.visibility_m).exp();
                    let c = base_colour(tag);
                    std::array::from_fn(|k| c[k] * lambert * haze + water[k] * (1.0 - haze))
                }
            };
            let i = (row * w + col) * 3;
            for k in 0..3 {
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                {
                    rgb[i + k] = (colour[k].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
    }
    Image {
        width: cfg.width,
        height: cfg.height,
        rgb,
    }
}

/// PNG encoding (8-bit RGB).
pub fn encode_png(img: &Image) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, img.width, img.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&img.rgb)?;
    }
    Ok(out)
}

/// The video frame that `meta` announces (the core sets its number and time), rendered now from the
/// vehicle's camera: PNG payload, metadata with the image size as attachment. The agent process and
/// the latency experiment both publish exactly this message.
pub fn video_frame(
    sim: &Simulation,
    cfg: &CameraConfig,
    mut meta: shared::wire::protocol::VideoFrameMeta,
) -> Result<shared::wire::protocol::Message, png::EncodingError> {
    let image = render(sim, cfg);
    meta.width = image.width;
    meta.height = image.height;
    let png = encode_png(&image)?;
    Ok(shared::wire::protocol::Message::video(
        &meta.vehicle,
        &meta,
        png,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_settings_out_of_range_are_named_with_the_value() {
        assert_eq!(CameraConfig::default().validate(), Ok(()));
        let wide = CameraConfig {
            width: 4000,
            ..CameraConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            wide,
            CameraConfigError::Size {
                width: 4000,
                height: 120
            }
        );
        assert_eq!(
            wide.to_string(),
            "camera size must be within 1x1..=1920x1080, got 4000x120"
        );
        let fov = CameraConfig {
            fov_deg: 180.0,
            ..CameraConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            fov.to_string(),
            "camera fov_deg must be within 1..170, got 180"
        );
        let rate = CameraConfig {
            rate_hz: f64::NAN,
            ..CameraConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            rate.to_string(),
            "camera rate_hz must be within (0, 60], got NaN"
        );
        let murky = CameraConfig {
            visibility_m: 0.0,
            ..CameraConfig::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            murky.to_string(),
            "camera range_m and visibility_m must be positive"
        );
    }
}
