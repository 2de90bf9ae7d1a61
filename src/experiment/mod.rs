//! Layer 4: repeatable experiments that produce tables of figures (seeded, written as JSON).

pub mod detection;
pub mod features;
pub mod locate;
pub mod plot;
pub mod repeatability;
pub mod rig_model;
