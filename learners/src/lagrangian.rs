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
//!   `lambda <- clamp(lambda + multiplier_lr * (cost - d), 0, MAX_MULTIPLIER)`;
//! - or, with `multiplier_signal = "execution"`, one multiplicative step
//!   per evaluation on the deterministic policy's cost over the
//!   `constraint_seeds` episodes, by its error relative to d:
//!   `lambda <- clamp(lambda * exp(multiplier_log_lr * clamp((a - d) / d, -1, 1)), 0, MAX_MULTIPLIER)`,
//!   from `multiplier_init` (> 0), where `a` is the mean of that cost over
//!   the last `multiplier_window` evaluations (at 1, the default, the cost
//!   itself).
//!   Why: the exploring policy's noise drives vehicles dry at a rate no
//!   price brings below small limits (0.0024 to 0.0039 per vehicle-step in
//!   the `full` campaign whatever d), so under the training signal the
//!   multiplier only rises, and its level is set by the first thousands of
//!   steps, when the young fleet runs dry on most vehicle-steps; an
//!   additive step on the deployed policy's cost either barely moves near
//!   d (errors of 10^-3) or, large enough to move, shoots to thousands in
//!   those first steps (to 8,000 in one try, whose fleet then ran dry more
//!   often, not less).
//!   A relative, bounded step moves the price by at most a factor
//!   `exp(multiplier_log_lr)` per evaluation whatever d, and settles where
//!   the deployed policy's cost meets d. On one evaluation's cost it
//!   settles where the clipped error averages 0, the *median* cost when
//!   costs are skewed (a few events most evaluations, ten times more in
//!   some); a window's mean rarely reaches the clip, so with a window the
//!   price settles where the mean cost meets d.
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
pub const COLUMNS: [&str; 5] = [
    "step",
    "multiplier",
    "train_cost",
    "eval_cost",
    "constraint_cost",
];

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
    /// The cost the multiplier read at this evaluation under
    /// `multiplier_signal = "execution"` (the `constraint_seeds`
    /// episodes); empty under the training signal.
    #[serde(default)]
    pub constraint_cost: Option<f64>,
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
    /// The execution signal's last constraint-episode costs, newest last,
    /// at most `multiplier_window` of them (empty in checkpoints written
    /// before the window existed, whose window was 1).
    #[serde(default)]
    pub recent_costs: Vec<f64>,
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

    /// Sums one environment step's costs for the next row without moving
    /// the multiplier (the execution signal moves it at evaluations).
    pub fn observe_only(&mut self, costs: &[f32]) {
        if !costs.is_empty() {
            self.cost_sum += costs.iter().map(|&c| c as f64).sum::<f64>() / costs.len() as f64;
        }
        self.steps += 1;
    }

    /// One multiplicative step on the deterministic policy's `cost` against
    /// `cost_limit` (> 0), if any step was observed since the last row (the
    /// warm-up's evaluations leave it alone); returns the new value.
    ///
    /// The step reads the mean of this `cost` and the costs of the
    /// `window - 1` evaluations before it (1: this `cost` alone, exactly),
    /// by its error relative to `cost_limit`, clipped to [-1, 1].
    pub fn step_on_execution(
        &mut self,
        cost: f64,
        cost_limit: f64,
        log_lr: f64,
        window: usize,
    ) -> f64 {
        if self.steps > 0 {
            self.recent_costs.push(cost);
            let excess = self.recent_costs.len().saturating_sub(window.max(1));
            self.recent_costs.drain(..excess);
            // The mean of one cost is that cost exactly (x / 1), so a
            // window of 1 is the rule before the window existed, bit for bit.
            let mean = self.recent_costs.iter().sum::<f64>() / self.recent_costs.len() as f64;
            let error = ((mean - cost_limit) / cost_limit).clamp(-1.0, 1.0);
            self.value = (self.value * (log_lr * error).exp()).clamp(0.0, MAX_MULTIPLIER);
        }
        self.value
    }

    /// Adds the row of an evaluation at `step` and starts the next sums.
    pub fn record(&mut self, step: u64, eval_cost: f64) {
        self.record_with(step, eval_cost, None);
    }

    /// [`Multiplier::record`], with the cost the execution signal read.
    pub fn record_with(&mut self, step: u64, eval_cost: f64, constraint_cost: Option<f64>) {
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
            constraint_cost,
        });
        self.cost_sum = 0.0;
        self.steps = 0;
    }

    /// Writes every row to `dir/lagrangian.csv` atomically.
    pub fn write_csv(&self, dir: &Path) -> Result<()> {
        let mut text = COLUMNS.join(",") + "\n";
        for r in &self.rows {
            let constraint = r.constraint_cost.map(|c| c.to_string()).unwrap_or_default();
            text.push_str(&format!(
                "{},{},{},{},{constraint}\n",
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
    fn the_execution_signal_moves_by_a_bounded_factor_once_per_row_and_keeps_the_training_cost() {
        let mut m = Multiplier::new(10.0);
        assert_eq!(
            m.step_on_execution(1.0, 0.25, 0.5, 1),
            10.0,
            "no step observed yet"
        );
        for _ in 0..4 {
            m.observe_only(&[1.0, 0.0]);
        }
        assert_eq!(m.value, 10.0, "the training cost alone does not move it");
        // Cost 0.375 against 0.25: a relative error of 0.5, times 0.5.
        let v = m.step_on_execution(0.375, 0.25, 0.5, 1);
        assert!((v - 10.0 * 0.25f64.exp()).abs() < 1e-12);
        m.record_with(4, 0.1, Some(0.375));
        assert_eq!(m.rows[0].train_cost, 0.5);
        assert_eq!(m.rows[0].constraint_cost, Some(0.375));
        // Far above the limit: at most a factor exp(log_lr); at 0, exp(-log_lr).
        m.observe_only(&[0.0, 0.0]);
        assert!((m.step_on_execution(100.0, 0.25, 0.5, 1) - v * 0.5f64.exp()).abs() < 1e-12);
        m.record(5, 0.0);
        m.observe_only(&[0.0, 0.0]);
        assert!((m.step_on_execution(0.0, 0.25, 0.5, 1) - v).abs() < 1e-12);
        m.observe_only(&[0.0, 0.0]);
        assert_eq!(m.step_on_execution(1.0, 1e-9, 1e3, 1), MAX_MULTIPLIER);
    }

    /// The `full` campaign's execution signal, one evaluation's cost at a
    /// time, held the mean cost of skewed evaluations above the aim: the
    /// clip weighs an evaluation ten times the aim like one twice the aim.
    #[test]
    fn clipping_each_evaluation_settles_at_the_median_cost_and_a_window_at_the_mean() {
        // Four evaluations at half the aim and one at five times it: the
        // median is below the aim, the mean (1.4) above it.
        let costs = [0.5, 0.5, 0.5, 0.5, 5.0];
        let run = |window: usize| {
            let mut m = Multiplier::new(10.0);
            for _ in 0..50 {
                for &cost in &costs {
                    m.observe_only(&[0.0]);
                    m.step_on_execution(cost, 1.0, 0.05, window);
                    m.record(0, 0.0);
                }
            }
            m
        };
        let each = run(1);
        assert!(
            each.value < 10.0 * 0.5,
            "one cost at a time: the price falls to {}",
            each.value
        );
        assert_eq!(
            each.recent_costs,
            vec![5.0],
            "a window of 1 keeps the newest cost"
        );
        let windowed = run(10);
        assert!(
            windowed.value > 10.0 * 2.0,
            "the mean above the aim: the price rises to {}",
            windowed.value
        );
        assert_eq!(
            windowed.recent_costs.len(),
            10,
            "the window holds its last 10 costs"
        );
        // A young fleet's cost (1000 x the aim) raises the price for as
        // long as it is in the window, 10 evaluations, and no longer.
        let mut m = windowed.clone();
        for (i, cost) in [1000.0].into_iter().chain([0.0; 10]).enumerate() {
            let before = m.value;
            m.observe_only(&[0.0]);
            let after = m.step_on_execution(cost, 1.0, 0.05, 10);
            assert_eq!(
                after > before,
                i < 10,
                "evaluation {i}: {before} -> {after}"
            );
        }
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
                eval_cost: 0.125,
                constraint_cost: None,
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
            Some("step,multiplier,train_cost,eval_cost,constraint_cost")
        );
        assert_eq!(text.lines().count(), 3);
        assert!(text.lines().nth(1).unwrap().ends_with(",0.125,"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
