//! Unit conversion and visualisation.

use optflow::{Flow, flow_to_rgb, write_flow_png};

#[test]
fn domain_velocity_scales_and_flips_y() {
    let flow = Flow::from_fn(4, 2, |x, y| (x as f32, 1.0 + y as f32));
    // 4 px span 2 domain units: dx = 0.5; 30 fps.
    let vel = flow.to_domain_velocity(2.0, 30.0).unwrap();
    assert_eq!((vel.width, vel.height), (4, 2));
    for k in 0..8 {
        assert!((vel.vx[k] - flow.u[k] * 15.0).abs() < 1e-6);
        // Down the image (v > 0) is negative domain y.
        assert!((vel.vy[k] + flow.v[k] * 15.0).abs() < 1e-6);
        assert!(vel.vy[k] < 0.0);
    }
    assert!(flow.to_domain_velocity(0.0, 30.0).is_err());
    assert!(flow.to_domain_velocity(2.0, f32::NAN).is_err());
}

#[test]
fn endpoint_error_of_a_known_offset() {
    let a = Flow::zeros(10, 10);
    let b = Flow::from_fn(10, 10, |_, _| (3.0, 4.0));
    assert!((a.average_endpoint_error(&b, 2).unwrap() - 5.0).abs() < 1e-6);
    assert!(a.average_endpoint_error(&b, 5).is_err());
    assert!(a.average_endpoint_error(&b, usize::MAX).is_err());
    assert!(a.average_endpoint_error(&Flow::zeros(9, 10), 0).is_err());
}

#[test]
fn png_round_trip() {
    let flow = Flow::from_fn(48, 32, |x, y| (x as f32 - 24.0, y as f32 - 16.0));
    let path = std::env::temp_dir().join(format!("optflow-test-{}.png", std::process::id()));
    write_flow_png(&flow, &path, None).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    std::fs::remove_file(&path).ok();
    assert_eq!(img.dimensions(), (48, 32));
    let rgb = flow_to_rgb(&flow, None).unwrap();
    assert_eq!(img.as_raw(), &rgb);
    // Centre pixel has (almost) zero flow: white.
    let centre = &rgb[(16 * 48 + 24) * 3..(16 * 48 + 24) * 3 + 3];
    assert_eq!(centre, &[255, 255, 255]);
}

#[test]
fn empty_flow_does_not_panic() {
    let flow = Flow::zeros(0, 0);
    assert!(flow_to_rgb(&flow, None).unwrap().is_empty());
    let path = std::env::temp_dir().join(format!("optflow-empty-{}.png", std::process::id()));
    let _ = write_flow_png(&flow, &path, None);
    std::fs::remove_file(&path).ok();
    assert!(flow.to_domain_velocity(1.0, 1.0).is_err());
}

#[test]
fn png_write_errors_are_reported() {
    let flow = Flow::zeros(4, 4);
    let path = std::env::temp_dir().join("optflow-no-such-dir/x/flow.png");
    assert!(matches!(
        write_flow_png(&flow, &path, None),
        Err(optflow::FlowError::Image(_))
    ));
}
