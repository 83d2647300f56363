//! blindspots: discover where a simulator-trained policy will fail in the real
//! world, from a limited budget of noisy oracle feedback (Ramakrishnan et al.,
//! AAMAS 2018). See ARCHITECTURE.md for the map of this crate.

pub mod aggregate;
pub mod byo;
pub mod cli;
pub mod config;
pub mod domain;
pub mod evaluate;
pub mod feedback;
pub mod manifest;
pub mod model;
pub mod names;
pub mod oracle;
pub mod pipeline;
pub mod report;
pub mod rl;
pub mod seed;
pub mod study;
pub mod table;
pub mod ui;
