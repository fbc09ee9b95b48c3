//! The studies, apart from the pipeline they measure: the chapter-6 experiments and their
//! learning curves, the scaling benchmark, the reference controllers (LQR, tuned linear
//! feedback) the learned ones are compared with, and the pendulum's optimum.

pub mod bench;
pub mod experiment;
pub mod optimum;
pub mod plot;
pub mod reference;
