//! Guided scenarios: the fluid follows analytic targets.

mod scenario;
