//! # env-core
//!
//! The mobile-sensing world of the ConComm paper ("Consensual Communication
//! for Mobile Sensing", sections 3, 4.1 and 6.1) as a fast, deterministic
//! Rust library: battery-powered vehicles move over a W x H grid of event
//! points whose intensities follow an hour-of-day profile plus fresh noise,
//! and each vehicle is rewarded for its share of the events it senses.
//!
//! - [`WorldConfig`]: every parameter, with the paper's defaults, loadable
//!   from TOML/JSON and validated field by field.
//! - [`EventMap`]: the hourly level table and stations, from a procedural
//!   city, a real street graph or a file.
//! - [`World`]: `reset`, `observe`, `aggregate_messages`, `step`.
//! - [`VecWorld`]: M worlds stepped in parallel with auto-reset.
//! - [`execution`]: the execution phase's statistics, shared by every learner.
//!
//! ```
//! use env_core::{World, WorldConfig};
//! let mut world = World::new(WorldConfig::paper()).unwrap();
//! world.reset(42);
//! let n = world.num_vehicles();
//! let mut obs = vec![0.0; n * world.obs_dim()];
//! let mut rewards = vec![0.0; n];
//! let actions = vec![1.0; 2 * n]; // speed 1, angle 1 rad for everyone
//! let info = world.step(&actions, &mut rewards).unwrap();
//! world.observe(&mut obs).unwrap();
//! let shares: f32 = rewards.iter().sum();
//! assert!((shares - (info.team_sensing_reward - info.penalty_total)).abs() < 1e-3);
//! ```

pub mod action;
pub mod comm;
pub mod config;
mod coverage;
pub mod error;
pub mod execution;
pub mod files;
pub mod map;
pub mod math;
pub mod memory;
pub mod observation;
pub mod policy;
pub mod render;
pub mod rng;
pub mod shield;
pub mod tensorboard;
pub mod vec_world;
pub mod world;

pub use config::{
    ActionMapping, Aggregation, CommConfig, ConfigLayers, Depletion, MapConfig, MapSource,
    PatchValues, Receivers, Shield, StartHour, ValidConfig, WorldConfig,
};
pub use error::{EnvError, Result};
pub use map::EventMap;
pub use observation::ObservationLayout;
pub use vec_world::{VecStepBuffers, VecStepOut, VecWorld, VecWorldSnapshot, VehicleStep};
pub use world::{StepInfo, World, WorldSnapshot};
