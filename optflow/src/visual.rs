//! Flow visualisation with the Middlebury colour wheel (Baker et al. 2011).

use std::path::Path;

use crate::{Flow, FlowError};

/// Hue segments of the wheel: red→yellow, yellow→green, green→cyan, cyan→blue, blue→magenta,
/// magenta→red, in numbers of colours.
const SEGMENTS: [usize; 6] = [15, 6, 4, 11, 13, 6];

fn colour_wheel() -> Vec<[f32; 3]> {
    let mut wheel = Vec::with_capacity(SEGMENTS.iter().sum());
    for (s, &n) in SEGMENTS.iter().enumerate() {
        for i in 0..n {
            let t = i as f32 / n as f32;
            wheel.push(match s {
                0 => [1.0, t, 0.0],
                1 => [1.0 - t, 1.0, 0.0],
                2 => [0.0, 1.0, t],
                3 => [0.0, 1.0 - t, 1.0],
                4 => [t, 0.0, 1.0],
                _ => [1.0, 0.0, 1.0 - t],
            });
        }
    }
    wheel
}

/// Colours a flow field: hue encodes the direction, saturation the magnitude.
///
/// A vector of length `max_magnitude` (pixels per frame) or more is fully saturated (longer ones
/// are darkened to 75 %); zero flow is white; non-finite vectors are black. `None` scales by the
/// field's own [`Flow::max_magnitude`]. Directions follow the image: `u` right, `v` down, so
/// flow to the right is red, down the image yellow, to the left cyan and up the image
/// blue-violet (the Middlebury convention). Returns `width * height * 3` bytes of row-major RGB.
///
/// # Errors
/// [`FlowError::DataLength`] if a buffer does not match the size and
/// [`FlowError::InvalidParameter`] if `max_magnitude` is not finite and positive.
pub fn flow_to_rgb(flow: &Flow, max_magnitude: Option<f32>) -> Result<Vec<u8>, FlowError> {
    flow.check()?;
    let max = match max_magnitude {
        Some(m) if m.is_finite() && m > 0.0 => m,
        Some(m) => {
            return Err(FlowError::InvalidParameter {
                name: "max_magnitude",
                reason: format!("must be finite and positive, got {m}"),
            });
        }
        None => match flow.max_magnitude() {
            m if m > 0.0 => m,
            _ => 1.0,
        },
    };
    let wheel = colour_wheel();
    let n = wheel.len();
    let mut rgb = Vec::with_capacity(flow.u.len() * 3);
    for (&u, &v) in flow.u.iter().zip(&flow.v) {
        if !(u.is_finite() && v.is_finite()) {
            rgb.extend_from_slice(&[0, 0, 0]);
            continue;
        }
        let (fx, fy) = (u / max, v / max);
        let rad = fx.hypot(fy);
        let a = (-fy).atan2(-fx) / std::f32::consts::PI;
        let fk = (a + 1.0) / 2.0 * (n - 1) as f32;
        let k0 = (fk.floor() as usize).min(n - 1);
        let k1 = (k0 + 1) % n;
        let f = fk - k0 as f32;
        for (c0, c1) in wheel[k0].iter().zip(&wheel[k1]) {
            let c = (1.0 - f) * c0 + f * c1;
            let c = if rad <= 1.0 {
                1.0 - rad * (1.0 - c)
            } else {
                0.75 * c
            };
            rgb.push((255.0 * c).round().clamp(0.0, 255.0) as u8);
        }
    }
    Ok(rgb)
}

/// Writes [`flow_to_rgb`] of `flow` as an 8-bit RGB PNG.
///
/// # Errors
/// As [`flow_to_rgb`], plus [`FlowError::Image`] if encoding or writing fails and
/// [`FlowError::InvalidParameter`] if the size does not fit a PNG.
pub fn write_flow_png(
    flow: &Flow,
    path: impl AsRef<Path>,
    max_magnitude: Option<f32>,
) -> Result<(), FlowError> {
    let rgb = flow_to_rgb(flow, max_magnitude)?;
    let too_big = || FlowError::InvalidParameter {
        name: "flow",
        reason: format!("{}×{} does not fit a PNG", flow.width, flow.height),
    };
    let w = u32::try_from(flow.width).map_err(|_| too_big())?;
    let h = u32::try_from(flow.height).map_err(|_| too_big())?;
    image::save_buffer_with_format(
        path,
        &rgb,
        w,
        h,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheel_has_the_middlebury_55_colours() {
        assert_eq!(colour_wheel().len(), 55);
    }

    #[test]
    fn zero_is_white_and_directions_get_their_hues() {
        let flow = Flow {
            width: 4,
            height: 1,
            u: vec![0.0, 1.0, 0.0, -1.0],
            v: vec![0.0, 0.0, 1.0, 0.0],
        };
        let rgb = flow_to_rgb(&flow, Some(1.0)).unwrap();
        assert_eq!(&rgb[0..3], &[255, 255, 255]);
        // Right: red.
        assert_eq!(&rgb[3..6], &[255, 0, 0]);
        // Down: yellow.
        assert!(
            rgb[6] > 200 && rgb[7] > 200 && rgb[8] < 30,
            "{:?}",
            &rgb[6..9]
        );
        // Left: cyan.
        assert!(
            rgb[9] < 30 && rgb[10] > 200 && rgb[11] > 200,
            "{:?}",
            &rgb[9..12]
        );
    }

    #[test]
    fn bad_scale_is_an_error() {
        let flow = Flow::zeros(2, 2);
        assert!(flow_to_rgb(&flow, Some(f32::NAN)).is_err());
        assert!(flow_to_rgb(&flow, Some(0.0)).is_err());
        assert_eq!(flow_to_rgb(&flow, None).unwrap(), vec![255; 12]);
    }
}
