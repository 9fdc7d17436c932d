//! # learners
//!
//! Native Rust multi-agent learners for the mobile-sensing world (env-core):
//! ConComm (learned messages plus a mutual-information reward), ConComm
//! without MI, and independent DDPG, with parameters shared across vehicles
//! as in the paper. No Python involved.
//!
//! Data flow, one module each: world (env-core) -> observation
//! (`env_core::observation`) -> message and aggregate
//! ([`acting::ActingState::listen`], over `env_core::comm`) -> action
//! ([`acting::ActingState::act`], mapped by [`action`]) -> reward
//! (`World::step`) -> replay ([`replay`]) -> update
//! ([`agent::Agent::update`]), driven by [`train::Trainer::run`] over a
//! [`state::TrainState`] (what a checkpoint saves, [`checkpoint`]); the
//! execution phase is [`eval`]; [`probe`] measures what the messages carry.

pub mod acting;
pub mod action;
pub mod agent;
pub mod animate;
pub mod attention;
pub mod checkpoint;
pub mod config;
pub mod error;
pub mod eval;
mod failpoint;
pub mod lagrangian;
pub mod lock;
pub mod metrics;
pub mod mi;
pub mod networks;
pub mod nn;
pub mod plot;
pub mod probe;
pub mod replay;
pub mod run_folder;
pub mod safetensors_file;
mod shards;
pub mod state;
pub mod train;

pub use config::{Algo, TrainConfig};
pub use error::{LearnError, Result};
