//! The three views of one waypoint, each a 256 x 256 picture over the road map: occupancy
//! (observed red, occluded green), flow (hue = direction of motion, brightness = speed) and
//! flow-traced occupancy (the flow-origin occupancy warped by the flow, orange).

use super::image::Image;

/// The colour of observed-vehicle occupancy.
pub const RED: [u8; 3] = [255, 48, 48];
/// The colour of occluded-vehicle occupancy.
pub const GREEN: [u8; 3] = [48, 230, 48];
/// The colour of flow-traced occupancy.
pub const ORANGE: [u8; 3] = [255, 170, 0];
/// Waymo's visualisation raises probabilities to 1/1.6 so that faint ones stay visible.
const GAMMA: f32 = 1.6;

/// The road map's RGB bytes from `input.map_image` (`[256,256,3]` int8 codes / 256, the model's
/// reading of the authors' raster): byte = round(v * 256) as i8 as u8.
pub fn map_bytes(map_image: &[f32]) -> Vec<u8> {
    map_image.iter().map(|&v| ((v * 256.0).round().clamp(-128.0, 127.0) as i8) as u8).collect()
}

/// The map as a grey picture (luminance scaled by `dim`; the map is bright lines on black).
/// Grey, so that its red stop signs and green-yellow lines are not mistaken for occupancy.
pub fn map_layer(map: &[u8], side: usize, dim: f32) -> Image {
    let rgb = map
        .chunks_exact(3)
        .flat_map(|c| {
            let l = (0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32) * dim;
            [l.round() as u8; 3]
        })
        .collect();
    Image { width: side, height: side, rgb }
}

fn mix(base: [u8; 3], top: [u8; 3], alpha: f32) -> [u8; 3] {
    let a = alpha.clamp(0.0, 1.0);
    [0, 1, 2].map(|i| (base[i] as f32 * (1.0 - a) + top[i] as f32 * a).round() as u8)
}

/// Paint `color` over `img` with per-pixel alpha `amount^(1/gamma)` (`amount` in [0, 1]).
pub fn overlay(img: &mut Image, amount: &[f32], color: [u8; 3]) {
    for (i, &v) in amount.iter().enumerate() {
        if v > 0.0 {
            let (x, y) = (i % img.width, i / img.width);
            let c = mix(img.get(x, y), color, v.clamp(0.0, 1.0).powf(1.0 / GAMMA));
            img.set(x, y, c);
        }
    }
}

/// Observed (red) and occluded (green) occupancy over the dimmed map.
pub fn occupancy(map: &[u8], side: usize, observed: &[f32], occluded: &[f32]) -> Image {
    let mut img = map_layer(map, side, 0.45);
    overlay(&mut img, observed, RED);
    overlay(&mut img, occluded, GREEN);
    img
}

/// HSV (s = 1) to RGB bytes; `h` in turns.
fn hsv(h: f32, v: f32) -> [u8; 3] {
    let h6 = h.rem_euclid(1.0) * 6.0;
    let x = 1.0 - (h6 % 2.0 - 1.0).abs();
    let (r, g, b) = match h6 as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [r, g, b].map(|c: f32| (c * v * 255.0).round() as u8)
}

/// The colour of one backward-flow vector (dx, dy in cells, y down): hue from the direction of
/// motion (the opposite of the backward flow; east red, north yellow-green, west cyan, south
/// blue-violet), brightness from the speed relative to `scale`: `sqrt(min(speed / scale, 1))`,
/// so that slow agents stay visible beside fast ones (0 = black, `scale` and more = full).
pub fn flow_color(dx: f32, dy: f32, scale: f32) -> [u8; 3] {
    let (mx, my_up) = (-dx, dy); // motion, with y pointing up
    let mag = (dx * dx + dy * dy).sqrt();
    let v = if scale > 0.0 { (mag / scale).min(1.0).sqrt() } else { 0.0 };
    hsv(my_up.atan2(mx) / std::f32::consts::TAU, v)
}

/// The flow field as colour, the map faintly underneath where the flow is dark.
pub fn flow(map: &[u8], side: usize, flow: &[f32], scale: f32) -> Image {
    let mut img = map_layer(map, side, 0.3);
    for i in 0..side * side {
        let c = flow_color(flow[2 * i], flow[2 * i + 1], scale);
        let (x, y) = (i % side, i / side);
        let m = img.get(x, y);
        img.set(x, y, [0, 1, 2].map(|j| c[j].max(m[j])));
    }
    img
}

/// Flow-traced occupancy (orange) over the dimmed map.
pub fn traced(map: &[u8], side: usize, traced: &[f32]) -> Image {
    let mut img = map_layer(map, side, 0.45);
    overlay(&mut img, traced, ORANGE);
    img
}

/// A colour wheel of [`flow_color`] (motion direction as seen from the centre), `d` pixels wide.
pub fn flow_wheel(d: usize) -> Image {
    let mut img = Image::new(d, d, [24, 24, 24]);
    let r = d as f32 / 2.0;
    for y in 0..d {
        for x in 0..d {
            let (ox, oy) = (x as f32 + 0.5 - r, y as f32 + 0.5 - r);
            if ox * ox + oy * oy <= r * r {
                // Motion (ox, oy) is backward flow (-ox, -oy).
                img.set(x, y, flow_color(-ox, -oy, r));
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn map_codes_round_trip() {
        // Grey 146 is stored as int8 -110, read by the model as -110/256.
        let bytes = [0u8, 146, 255, 127, 128];
        let codes: Vec<f32> = bytes.iter().map(|&b| (b as i8) as f32 / 256.0).collect();
        assert_eq!(map_bytes(&codes), bytes);
    }
    #[test]
    fn flow_colours() {
        // Moving east (backward flow points west): red at full speed, black when still.
        assert_eq!(flow_color(-2.0, 0.0, 2.0), [255, 0, 0]);
        assert_eq!(flow_color(0.0, 0.0, 2.0), [0, 0, 0]);
        // A quarter of the full speed is half as bright.
        assert_eq!(flow_color(-1.0, 0.0, 4.0), [128, 0, 0]);
    }
}
