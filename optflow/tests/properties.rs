//! Property tests on small frames.

use optflow::{HornSchunckParams, horn_schunck};
use proptest::prelude::*;

use crate::strategies::{frame_pair, params};

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn flow_is_finite_for_finite_input((a, b) in frame_pair(16, 40), p in params()) {
        let flow = horn_schunck(&a, &b, &p).unwrap();
        prop_assert!(flow.u.iter().chain(&flow.v).all(|x| x.is_finite()));
        prop_assert_eq!((flow.width, flow.height), (a.width, a.height));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 8, ..ProptestConfig::default() })]

    /// Frames of 64–80 px exceed the size under which the solver stays serial, so the rayon
    /// path really runs.
    #[test]
    fn serial_equals_parallel((a, b) in frame_pair(64, 80), p in params()) {
        let serial = horn_schunck(&a, &b, &HornSchunckParams { parallel: false, ..p.clone() }).unwrap();
        let parallel = horn_schunck(&a, &b, &HornSchunckParams { parallel: true, ..p }).unwrap();
        prop_assert_eq!(serial, parallel);
    }
}
