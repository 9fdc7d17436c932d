//! The Lagrangian learner's multiplier (`lagrangian = true`): hard battery
//! constraints, the paper's future work, as a constrained MDP.
//!
//! The constraint is `E[cost] <= d` per vehicle-step, where the cost is the
//! world's signal (1 on a depletion event, `World::last_cost`) and `d` is
//! `cost_limit`. The Lagrangian `E[sensing] - lambda (E[cost] - d)` is
//! maximised by the learner and minimised by the multiplier:
//!
//! - the learner trains on `sensing - lambda * cost` in place of the
//!   world's `sensing - c * cost`: the replay keeps the sensing reward and
//!   the cost of every transition apart (`Replay::costs`) and the TD target
//!   prices the cost at the multiplier of the update, so old transitions
//!   are re-priced as the multiplier moves (`Replay::n_step_return`);
//! - the multiplier takes one projected dual-ascent step per environment
//!   step on the training fleet's mean cost, from the end of the warm-up
//!   (whose uniform moves are not the policy the constraint is on):
//!   `lambda <- clamp(lambda + multiplier_lr * (cost - d), 0, MAX_MULTIPLIER)`.
//!
//! Evaluations still price depletions at the world's `depletion_penalty`,
//! so a Lagrangian run's rewards compare with every other run's; each
//! evaluation also adds a row to `lagrangian.csv` (the multiplier, the
//! training cost since the last row and the execution phase's cost).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::Result;

/// The multiplier's upper bound: a price far above any sensing reward (tens
/// per step), which keeps it finite when the limit cannot be met (a limit
/// of 0 on a map where some depletion is unavoidable).
pub const MAX_MULTIPLIER: f64 = 1e4;

/// Columns of `lagrangian.csv`.
pub const COLUMNS: [&str; 4] = ["step", "multiplier", "train_cost", "eval_cost"];

/// One row of `lagrangian.csv`, written beside each metrics row.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiplierRow {
    /// Environment steps trained so far.
    pub step: u64,
    /// The multiplier after that step.
    pub multiplier: f64,
    /// The training fleet's depletion events per vehicle-step since the
    /// last row.
    pub train_cost: f64,
    /// The execution phase's depletion events per vehicle-step.
    pub eval_cost: f64,
}

/// The multiplier and what its rows sum (part of a checkpoint, so that a
/// resumed run continues it exactly).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Multiplier {
    /// The current price of one depletion event, in reward units.
    pub value: f64,
    /// Sum of the fleet's mean cost per step since the last row.
    pub cost_sum: f64,
    /// Steps summed in `cost_sum`.
    pub steps: u64,
    /// Rows written so far.
    pub rows: Vec<MultiplierRow>,
}

impl Multiplier {
    /// A multiplier at `init`.
    pub fn new(init: f64) -> Self {
        Self {
            value: init,
            ..Self::default()
        }
    }

    /// One dual-ascent step on one environment step's costs (one per
    /// vehicle); returns the new value.
    pub fn observe(&mut self, costs: &[f32], cost_limit: f64, lr: f64) -> f64 {
        let cost = if costs.is_empty() {
            0.0
        } else {
            costs.iter().map(|&c| c as f64).sum::<f64>() / costs.len() as f64
        };
        self.cost_sum += cost;
        self.steps += 1;
        self.value = (self.value + lr * (cost - cost_limit)).clamp(0.0, MAX_MULTIPLIER);
        self.value
    }

    /// Adds the row of an evaluation at `step` and starts the next sums.
    pub fn record(&mut self, step: u64, eval_cost: f64) {
        let train_cost = if self.steps == 0 {
            0.0
        } else {
            self.cost_sum / self.steps as f64
        };
        self.rows.push(MultiplierRow {
            step,
            multiplier: self.value,
            train_cost,
            eval_cost,
        });
        self.cost_sum = 0.0;
        self.steps = 0;
    }

    /// Writes every row to `dir/lagrangian.csv` atomically.
    pub fn write_csv(&self, dir: &Path) -> Result<()> {
        let mut text = COLUMNS.join(",") + "\n";
        for r in &self.rows {
            text.push_str(&format!(
                "{},{},{},{}\n",
                r.step, r.multiplier, r.train_cost, r.eval_cost
            ));
        }
        env_core::files::write_atomically(&dir.join("lagrangian.csv"), text.as_bytes())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_multiplier_rises_above_the_limit_falls_below_it_and_stays_in_bounds() {
        let mut m = Multiplier::new(1.0);
        // One of four vehicles depletes: cost 0.25 against a limit of 0.05.
        let v = m.observe(&[1.0, 0.0, 0.0, 0.0], 0.05, 2.0);
        assert!((v - (1.0 + 2.0 * 0.2)).abs() < 1e-12);
        // No depletion: it falls by lr * d per step, and never below 0.
        let v = m.observe(&[0.0; 4], 0.05, 2.0);
        assert!((v - 1.3).abs() < 1e-12);
        for _ in 0..100 {
            m.observe(&[0.0; 4], 0.05, 2.0);
        }
        assert_eq!(m.value, 0.0);
        // Every vehicle depleting with a huge step stops at the bound.
        m.observe(&[1.0; 4], 0.0, 1e9);
        assert_eq!(m.value, MAX_MULTIPLIER);
    }

    #[test]
    fn a_row_holds_the_mean_training_cost_since_the_last_row() {
        let mut m = Multiplier::new(0.0);
        m.observe(&[1.0, 0.0], 0.0, 0.1);
        m.observe(&[0.0, 0.0], 0.0, 0.1);
        m.record(2, 0.125);
        assert_eq!(
            m.rows[0],
            MultiplierRow {
                step: 2,
                multiplier: m.value,
                train_cost: 0.25,
                eval_cost: 0.125
            }
        );
        m.record(3, 0.0);
        assert_eq!(m.rows[1].train_cost, 0.0, "no steps since the last row");
        let dir = std::env::temp_dir().join(format!("lagrangian-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        m.write_csv(&dir).unwrap();
        let text = std::fs::read_to_string(dir.join("lagrangian.csv")).unwrap();
        assert_eq!(
            text.lines().next(),
            Some("step,multiplier,train_cost,eval_cost")
        );
        assert_eq!(text.lines().count(), 3);
        std::fs::remove_dir_all(&dir).ok();
    }
}
