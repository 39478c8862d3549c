//! The video stand-in: a small image from the vehicle's camera, made by casting one ray per pixel
//! into the physics scene and colouring by object (panel yellow, valve red, arm orange, seabed
//! sand) with Lambert shading and the blue-green haze of turbid water, encoded as PNG.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::sim::{RayTarget, Simulation};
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

/// The columns and rows of the image (inclusive) where a box can appear, with a margin of
/// [`CULL_MARGIN_PX`]; `None` when no pixel's ray can reach it. A box that reaches the camera's
/// plane (or behind it on both sides) may cover any pixel: the whole image.
#[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
fn screen_rect(
    target: &RayTarget,
    origin: &Point3<f64>,
    to_camera: &UnitQuaternion<f64>,
    half: f64,
    aspect: f64,
    (w, h): (usize, usize),
) -> Option<[usize; 4]> {
    let whole = Some([0, w - 1, 0, h - 1]);
    let (lo, hi) = (target.min, target.max);
    let mut corners = [Vector3::zeros(); 8];
    for (i, c) in corners.iter_mut().enumerate() {
        let p = Point3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        *c = to_camera * (p - origin);
    }
    // Every ray leaves the camera forwards (x > 0 in the camera frame).
    if corners.iter().all(|c| c.x < 0.0) {
        return None;
    }
    if corners.iter().any(|c| c.x < 1e-3) {
        return whole;
    }
    let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for c in &corners {
        let (u, v) = (c.y / c.x, c.z / c.x);
        u0 = u0.min(u);
        u1 = u1.max(u);
        v0 = v0.min(v);
        v1 = v1.max(v);
    }
    // Pixel centre col + 0.5 looks along u = (2 (col + 0.5) / w - 1) half, rows likewise.
    let col = |u: f64| (u / half + 1.0) * 0.5 * w as f64 - 0.5;
    let row = |v: f64| (v / (half * aspect) + 1.0) * 0.5 * h as f64 - 0.5;
    let span = |a: f64, b: f64, n: usize| -> Option<[usize; 2]> {
        let (a, b) = (a.floor() - CULL_MARGIN_PX, b.ceil() + CULL_MARGIN_PX);
        if b < 0.0 || a > (n - 1) as f64 || !(a.is_finite() && b.is_finite()) {
            return None;
        }
        Some([a.max(0.0) as usize, (b.min((n - 1) as f64)) as usize])
    };
    let [c0, c1] = span(col(u0), col(u1), w)?;
    let [r0, r1] = span(row(v0), row(v1), h)?;
    Some([c0, c1, r0, r1])
}

/// Pixels added around a box's projection before culling it: rounding of the rays' f32
/// directions is a tiny fraction of one.
const CULL_MARGIN_PX: f64 = 2.0;

/// Renders the camera image at the vehicle's current pose.
///
/// Each pixel's ray is tested only against the colliders whose bounds project onto that pixel
/// (`Simulation::cast_ray_among`, the same answer as `Simulation::cast_ray` to the last bit:
/// the test `culled_rendering_is_the_ray_queries_to_the_last_bit` checks whole frames), which
/// is most of the cost of a frame. The candidates of a pixel come from its tile's list, nearest
/// bounds first, so a near hit (the arm, a valve) lets the ray skip what lies behind it.
pub fn render(sim: &Simulation, cfg: &CameraConfig) -> Image {
    let (origin, cam_rot) = camera_pose(sim);
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    let half = (cfg.fov_deg.to_radians() * 0.5).tan();
    let aspect = cfg.height as f64 / cfg.width as f64;
    let mut targets = sim.ray_targets();
    targets.sort_by(|a, b| a.distance_to(&origin).total_cmp(&b.distance_to(&origin)));
    let to_camera = cam_rot.inverse();
    let rects: Vec<Option<[usize; 4]>> = targets
        .iter()
        .map(|t| screen_rect(t, &origin, &to_camera, half, aspect, (w, h)))
        .collect();
    let tiles = Tiles::new(&rects, (w, h));
    shade(cfg, cam_rot, |col, row, dir| {
        let seen = tiles.at(col, row).iter().filter_map(|&i| {
            rects[i]
                .filter(|[c0, c1, r0, r1]| (*c0..=*c1).contains(&col) && (*r0..=*r1).contains(&row))
                .map(|_| &targets[i])
        });
        sim.cast_ray_among(seen, &origin, dir, cfg.range_m)
    })
}

/// Side of the square tiles whose candidate lists a frame builds (pixels).
const TILE_PX: usize = 8;

/// For each tile of the image, the targets (by index, in the targets' order) whose screen
/// rectangle overlaps it: a pixel looks through its tile's few instead of all of them.
struct Tiles {
    across: usize,
    lists: Vec<Vec<usize>>,
}

impl Tiles {
    fn new(rects: &[Option<[usize; 4]>], (w, h): (usize, usize)) -> Self {
        let across = w.div_ceil(TILE_PX);
        let mut lists = vec![Vec::new(); across * h.div_ceil(TILE_PX)];
        for (i, rect) in rects.iter().enumerate() {
            let Some([c0, c1, r0, r1]) = *rect else {
                continue;
            };
            for ty in r0 / TILE_PX..=r1 / TILE_PX {
                for tx in c0 / TILE_PX..=c1 / TILE_PX {
                    lists[ty * across + tx].push(i);
                }
            }
        }
        Self { across, lists }
    }

    fn at(&self, col: usize, row: usize) -> &[usize] {
        &self.lists[(row / TILE_PX) * self.across + col / TILE_PX]
    }
}

/// Where the camera is and how it is turned (camera frame: x forward, y right, z down).
fn camera_pose(sim: &Simulation) -> (Point3<f64>, UnitQuaternion<f64>) {
    let profile = &sim.config().profile;
    let body = sim.vehicle_isometry();
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -profile.camera_tilt_rad);
    let origin = body * Point3::from(Vector3::from(profile.camera_position_m));
    (origin, body.rotation * tilt)
}

/// The image, each pixel coloured from what `cast` says its ray (column, row, direction) hits:
/// (tag, distance, surface normal).
fn shade(
    cfg: &CameraConfig,
    cam_rot: UnitQuaternion<f64>,
    cast: impl Fn(usize, usize, &Vector3<f64>) -> Option<(u128, f64, Vector3<f64>)>,
) -> Image {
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
            let colour = match cast(col, row, &dir) {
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
    use crate::{ArmCommand, ControlInput, SimConfig};
    use shared::models::scene::Scene;

    /// The image as the ray queries alone make it: every pixel asks the physics world.
    fn render_by_queries(sim: &Simulation, cfg: &CameraConfig) -> Image {
        let (origin, cam_rot) = camera_pose(sim);
        shade(cfg, cam_rot, |_, _, dir| {
            sim.cast_ray(&origin, dir, cfg.range_m)
        })
    }

    /// Culling is only a speed-up: frame after frame of a vehicle swaying in the strong current
    /// with its arm reaching across the picture, and at a larger size, the culled image is the
    /// ray queries' image byte for byte (so is the PNG the link carries).
    #[test]
    fn culled_rendering_is_the_ray_queries_to_the_last_bit() {
        let config = SimConfig {
            current: shared::models::vehicle::current::CurrentConfig::named("strong").unwrap(),
            ..SimConfig::default()
        };
        let mut sim = Simulation::new(config, Scene::default(), 3).unwrap();
        let sizes = [
            CameraConfig::default(),
            CameraConfig {
                width: 320,
                height: 240,
                fov_deg: 100.0,
                ..CameraConfig::default()
            },
        ];
        let mut frames = 0;
        let ready = sim.joints();
        for tick in 0..600 {
            // Sweep the arm's joints so its links cross the picture.
            let s = f64::from(tick) / 600.0;
            let mut joints = ready;
            for (i, q) in joints.iter_mut().enumerate() {
                *q += 0.6 * (6.0 * s + i as f64).sin();
            }
            let input = ControlInput {
                arm: ArmCommand::Joints(joints),
                ..ControlInput::station_keeping()
            };
            sim.tick(&input);
            if tick % 25 == 0 {
                for cfg in &sizes {
                    let fast = render(&sim, cfg);
                    assert_eq!(fast, render_by_queries(&sim, cfg), "tick {tick}, {cfg:?}");
                    frames += 1;
                }
            }
        }
        assert_eq!(frames, 48);
    }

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
