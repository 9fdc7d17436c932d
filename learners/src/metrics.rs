//! The metrics file of a run, `metrics.csv`: one row per evaluation. The
//! schema is shared with the Python baselines (docs/metrics.md); keep both
//! in step when it changes.

/// Column names, in order.
pub const COLUMNS: [&str; 21] = [
    "step",
    "wall_time_s",
    "sensing",
    "penalty",
    "avg_reward",
    "coverage",
    "train_reward",
    "critic_loss",
    "actor_loss",
    "variation_loss",
    "cross_entropy",
    "mutual_information",
    "updates",
    "charging_share",
    "stations_used",
    "mean_speed",
    "reward_spread",
    "q_mean",
    "return_mean",
    "message_std",
    "train_cost",
];

/// One evaluation row.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct MetricsRow {
    /// Environment steps trained so far.
    pub step: u64,
    /// Seconds since the run started (summed over resumed segments).
    pub wall_time_s: f64,
    /// Evaluation sensing reward per vehicle and step.
    pub sensing: f64,
    /// Evaluation battery penalty per vehicle and step.
    pub penalty: f64,
    /// Evaluation average step reward per vehicle (sensing - penalty).
    pub avg_reward: f64,
    /// Evaluation mean coverage fraction.
    pub coverage: f64,
    /// Mean reward per vehicle and step during training since the last row.
    pub train_reward: f64,
    /// Mean critic loss since the last row.
    pub critic_loss: f64,
    /// Mean actor loss since the last row.
    pub actor_loss: f64,
    /// Mean variation-network loss since the last row (0 without messages).
    pub variation_loss: f64,
    /// Mean cross entropy E[-log q(m_g | traj)] in nats since the last row.
    pub cross_entropy: f64,
    /// Mean MI estimate in nats since the last row.
    pub mutual_information: f64,
    /// Updates done so far.
    pub updates: u64,
    /// Evaluation share of vehicle-steps spent at a station.
    pub charging_share: f64,
    /// Evaluation stations holding at least 5% of the charging steps.
    pub stations_used: u64,
    /// Evaluation mean speed as a share of S_max.
    pub mean_speed: f64,
    /// Evaluation standard deviation of the vehicles' mean rewards.
    pub reward_spread: f64,
    /// Evaluation mean critic value in reward units (NaN without a critic).
    pub q_mean: f64,
    /// Evaluation discounted return that `q_mean` estimates.
    pub return_mean: f64,
    /// Evaluation standard deviation of messages across vehicles.
    pub message_std: f64,
    /// Depletion events per vehicle-step during training since the last
    /// row (the world's cost, as the exploring fleet met it; NaN in rows
    /// of checkpoints written before the column existed).
    #[serde(default = "f64_nan", deserialize_with = "nan_if_null")]
    pub train_cost: f64,
}

fn f64_nan() -> f64 {
    f64::NAN
}

/// JSON has no NaN: serde_json writes it as `null`, read back here as NaN,
/// so a row that lacked the column survives a second checkpoint.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl MetricsRow {
    /// Every column with its value, in [`COLUMNS`] order (the CSV's values,
    /// parsed back): what TensorBoard logs per evaluation.
    pub fn scalars(&self) -> Vec<(&'static str, f64)> {
        let csv = self.to_csv();
        COLUMNS
            .iter()
            .zip(csv.trim_end().split(','))
            .map(|(&c, v)| (c, v.parse::<f64>().unwrap_or(f64::NAN)))
            .collect()
    }

    /// The CSV header line (with newline).
    pub fn header() -> String {
        format!("{}\n", COLUMNS.join(","))
    }

    /// The row as a CSV line (with newline).
    pub fn to_csv(&self) -> String {
        format!(
            "{},{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            self.step,
            self.wall_time_s,
            self.sensing,
            self.penalty,
            self.avg_reward,
            self.coverage,
            self.train_reward,
            self.critic_loss,
            self.actor_loss,
            self.variation_loss,
            self.cross_entropy,
            self.mutual_information,
            self.updates,
            self.charging_share,
            self.stations_used,
            self.mean_speed,
            self.reward_spread,
            self.q_mean,
            self.return_mean,
            self.message_std,
            self.train_cost,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_without_train_cost_reads_as_nan_and_survives_a_second_round_trip() {
        let mut old = serde_json::to_value(MetricsRow::default()).unwrap();
        old.as_object_mut().unwrap().remove("train_cost");
        let row: MetricsRow = serde_json::from_value(old).unwrap();
        assert!(row.train_cost.is_nan());
        let again: MetricsRow =
            serde_json::from_str(&serde_json::to_string(&row).unwrap()).unwrap();
        assert!(again.train_cost.is_nan());
    }

    /// The schema is fixed in docs/metrics.md, which the Python writers are
    /// tested against too (tests/test_baselines.py).
    #[test]
    fn the_columns_are_the_documented_ones_in_order() {
        let doc = include_str!("../../docs/metrics.md");
        let section = doc.split("## metrics.csv").nth(1).unwrap();
        let section = section.split("\n## ").next().unwrap();
        let documented: Vec<&str> = section
            .lines()
            .filter_map(|l| l.strip_prefix("| `")?.split('`').next())
            .collect();
        assert_eq!(documented, COLUMNS);
    }

    #[test]
    fn row_has_one_value_per_column() {
        let line = MetricsRow::default().to_csv();
        assert_eq!(line.trim_end().split(',').count(), COLUMNS.len());
    }
}
