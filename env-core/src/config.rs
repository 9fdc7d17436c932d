//! The world's configuration: one typed struct, loaded from TOML or JSON,
//! overridable key by key, and validated field by field.
//!
//! Defaults are the paper's values (section 6.1) where it gives them. Every
//! choice the paper leaves open is a field here, and `docs/choices.md` lists
//! each with its reason.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{EnvError, Result};

/// Road-transport hour-of-day factors for Europe, hours 00-01 ... 23-24,
/// mean 1.0 over the day. Source: H. Denier van der Gon et al. (2011),
/// "Description of current temporal emission patterns and sensitivity of
/// predicted AQ for temporal emission patterns", TNO report for the EU FP7
/// MACC project, deliverable D_D-EMIS_1.3, GNFR sector F (road transport),
/// derived from European traffic counts. These are published figures.
pub const TNO_ROAD_TRANSPORT_PROFILE: [f64; 24] = [
    0.19, 0.09, 0.06, 0.05, 0.09, 0.22, 0.86, 1.84, 1.86, 1.41, 1.24, 1.20, 1.32, 1.44, 1.45, 1.59,
    2.03, 2.08, 1.51, 1.06, 0.74, 0.62, 0.61, 0.44,
];

/// The most charging stations a map may have: 4096. Every step looks up
/// each vehicle's nearest station, so the cost grows with the count; the
/// paper has 5, the `scale` scenario 16.
pub const MAX_STATIONS: usize = 4096;

/// What happens when a vehicle's battery falls below zero.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Depletion {
    /// The paper's relaxed reward (equation 8): the vehicle pays
    /// `depletion_penalty` on every step its battery is below zero and keeps
    /// moving and sensing.
    Relaxed,
    /// The paper's hard constraint (4): the vehicle stops for good in this
    /// episode (it can no longer move, sense, charge or broadcast) and pays
    /// `depletion_penalty` once.
    Hard,
}

/// How an action in the unit box [-1, 1]^2 (the Python action space; the
/// native actors' (0, 1)^2 outputs u map to 2 u - 1) becomes (speed, angle).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMapping {
    /// The paper's projection: speed = (u0 + 1) / 2 S_max, angle = (u1 + 1)
    /// pi. The angle has a seam: u1 = -1 and u1 = 1 are the same direction,
    /// so a gradient step never carries a policy across north, and a
    /// saturated output sticks there.
    Polar,
    /// A velocity: v = S_max u with its length capped at S_max; speed = |v|,
    /// angle = atan2(v_x, v_y) (x = sin phi, y = cos phi). Every direction
    /// and standing still (u = 0) are reachable without a seam.
    Cartesian,
}

/// A safety layer over the moves (docs/choices.md; not in the paper).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shield {
    /// Every move as the policy chose it (the paper).
    None,
    /// A move after which a vehicle could no longer reach a station before
    /// running dry becomes the move to its nearest station
    /// ([`crate::shield`] states the guarantee).
    Reserve,
}

/// What the event patch of an observation shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PatchValues {
    /// The intensity tau_e of every covered event (v0 observations).
    Intensity,
    /// The vehicle's share tau_e / k of every covered event, where k
    /// vehicles cover it: exactly the terms of its reward (eq. 7), so a
    /// vehicle sees when it shares a hotspot with others.
    Share,
}

/// Who hears a vehicle's broadcast.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Receivers {
    /// Every vehicle, including the sender (the paper's mean over all N).
    All,
    /// Only vehicles within `comm.range` of the sender (the sender always
    /// hears itself).
    Range,
}

/// How a receiver combines the messages it hears into m_g.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Aggregation {
    /// The paper's mean of the messages heard: m_g has k values.
    Mean,
    /// The mean, then the means of the messages weighted by the x and the y
    /// component of the offset from the receiver to each sender, divided by
    /// max(distance, 1): m_g has 3k values, so that a receiver can tell from
    /// which side what it hears comes. Not in the paper.
    Directional,
    /// A learned attention over the senders (TarMAC-style signatures and
    /// queries, Das et al. 2019): each message of length k is read as a
    /// query q (`comm.attention_dim` values), a signature s (as many) and a
    /// value v (the rest); receiver i hears the softmax-weighted sum of the
    /// values, weight of sender j proportional to exp(q_i . s_j / sqrt(d)).
    /// m_g has k - 2 d values. Not in the paper.
    Attention,
}

/// Where the map's hourly event levels come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapSource {
    /// A procedural city generated from `map.seed`; needs no files.
    Procedural,
    /// A street-segment CSV (columns of `shared/data/vienna_street_edges.csv`)
    /// at `map.path`, cut to the box around `map.centre_lat`/`map.centre_lon`.
    StreetGraph,
    /// A map saved with [`crate::EventMap::save`] at `map.path`; its own
    /// stations replace `stations`/`random_stations`.
    File,
}

impl MapSource {
    /// The name in config files (`procedural`, `street_graph`, `file`).
    pub fn name(self) -> &'static str {
        match self {
            MapSource::Procedural => "procedural",
            MapSource::StreetGraph => "street_graph",
            MapSource::File => "file",
        }
    }
}

/// The file of the Vienna street graph (the paper's area) in the data folder.
pub const VIENNA_FILE: &str = "vienna_street_edges.csv";

/// The project's shared data folder: `$CONCOMM_DATA_DIR`, else
/// `../shared/data` (beside the repository, seen from where a tool runs).
pub fn data_dir() -> std::path::PathBuf {
    std::env::var_os("CONCOMM_DATA_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from("../shared/data"))
}

/// A map as a person names it (`concomm --map`, an experiment's `map`, the
/// Python trainers): `procedural`, `vienna` (the street graph
/// [`VIENNA_FILE`] in `data_dir`), a street-graph `.csv` or a saved map
/// `.json`, as the `map.source` and `map.path` it stands for (`procedural`
/// gives an empty path, which clears one a config file set). The one place
/// these names are resolved, for Rust and Python.
pub fn named_map(name: &str, data_dir: &std::path::Path) -> Result<(MapSource, String)> {
    Ok(match name {
        "procedural" => (MapSource::Procedural, String::new()),
        "vienna" => (
            MapSource::StreetGraph,
            data_dir.join(VIENNA_FILE).display().to_string(),
        ),
        p if p.ends_with(".csv") => (MapSource::StreetGraph, p.to_string()),
        p if p.ends_with(".json") => (MapSource::File, p.to_string()),
        other => {
            return Err(EnvError::config(
                "map",
                format!(
                    "`{other}` names no map; expected procedural, vienna, a street-graph .csv or a map .json"
                ),
            ))
        }
    })
}

/// The hour the episode starts at: a fixed hour or one drawn at reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "Value", into = "Value")]
pub enum StartHour {
    /// Always start at this hour (0..=23).
    Fixed(u8),
    /// Draw the hour uniformly from 0..=23 at every reset (from the reset seed).
    Random,
}

impl TryFrom<Value> for StartHour {
    type Error = String;
    fn try_from(v: Value) -> std::result::Result<Self, String> {
        match &v {
            Value::String(s) if s == "random" => Ok(StartHour::Random),
            Value::Number(n) => match n.as_u64() {
                Some(h) if h < 24 => Ok(StartHour::Fixed(h as u8)),
                _ => Err(format!(
                    "start_hour: expected an hour 0..=23 or \"random\", got {n}"
                )),
            },
            other => Err(format!(
                "start_hour: expected an hour 0..=23 or \"random\", got {other}"
            )),
        }
    }
}

impl From<StartHour> for Value {
    fn from(h: StartHour) -> Value {
        match h {
            StartHour::Fixed(h) => Value::from(h),
            StartHour::Random => Value::from("random"),
        }
    }
}

/// The longest `map.path` accepted: 4096 bytes, Linux's `PATH_MAX`. The
/// config is stored in every checkpoint, so an unbounded string would make
/// a run whose checkpoint cannot be read back.
const MAX_PATH_BYTES: usize = 4096;

/// How the map is built.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Which builder makes the map. Default `procedural`, so that a fresh
    /// machine needs no data files.
    pub source: MapSource,
    /// Seed of the procedural city and of randomly placed stations.
    pub seed: u64,
    /// Number of city centres in the procedural city (1..=16). Default 2:
    /// one dense core and a secondary district, like most real cities.
    pub centres: u32,
    /// File read by the `street_graph` and `file` sources.
    pub path: String,
    /// Latitude of the box centre (street graph). Default: the paper's 48.16.
    pub centre_lat: f64,
    /// Longitude of the box centre (street graph). Default: the paper's 16.33.
    pub centre_lon: f64,
    /// Side of the square box in km (street graph). Default: the paper's 10.
    pub side_km: f64,
    /// Score weight of a local street (class `G`) per metre. Default 1.
    pub weight_local: f64,
    /// Score weight of a main street (class `L`) per metre. Default 3.
    pub weight_main: f64,
    /// Score weight of a federal road (class `B`) per metre. Default 6.
    pub weight_federal: f64,
    /// Hour-of-day factors (24 values, hours 00-01 ... 23-24) scaling every
    /// cell's static level: level(h) = round(static * p(h) / max p). Default:
    /// the European road-transport profile of Denier van der Gon et al. 2011.
    pub hourly_profile: Vec<f64>,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            source: MapSource::Procedural,
            seed: 0,
            centres: 2,
            path: String::new(),
            centre_lat: 48.16,
            centre_lon: 16.33,
            side_km: 10.0,
            weight_local: 1.0,
            weight_main: 3.0,
            weight_federal: 6.0,
            hourly_profile: TNO_ROAD_TRANSPORT_PROFILE.to_vec(),
        }
    }
}

/// The message channel between vehicles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommConfig {
    /// Who hears a broadcast. Default `all`, the paper's setting.
    pub receivers: Receivers,
    /// Range in grid units when `receivers = "range"`. Default 10 (a quarter
    /// of the paper's map side).
    pub range: f32,
    /// Probability that one message to one receiver is lost (0 <= p < 1).
    /// A vehicle never loses its own message. Default 0, the paper's setting.
    pub dropout: f32,
    /// How the messages heard are combined. Default `mean`, the paper's;
    /// `directional` made the native policies read their messages but
    /// lowered their reward (docs/ablations.md, "Whose Q trains a message").
    pub aggregation: Aggregation,
    /// Length d of the query and of the signature in each message with
    /// `aggregation = "attention"` (ignored otherwise). Default 2: two
    /// numbers let a receiver pick senders along two independent traits
    /// (TarMAC used 16 for messages of 32; ours are 6 to 10 long).
    pub attention_dim: usize,
}

impl Default for CommConfig {
    fn default() -> Self {
        Self {
            receivers: Receivers::All,
            range: 10.0,
            dropout: 0.0,
            aggregation: Aggregation::Mean,
            attention_dim: 2,
        }
    }
}

impl CommConfig {
    /// Length of one receiver's m_g for messages of length `k` (0 for
    /// attention messages too short to hold a query and a signature, which
    /// [`CommConfig::check_message_dim`] refuses).
    pub fn received_dim(&self, k: usize) -> usize {
        match self.aggregation {
            Aggregation::Mean => k,
            Aggregation::Directional => 3 * k,
            Aggregation::Attention => k.saturating_sub(2 * self.attention_dim),
        }
    }

    /// Whether messages of length `k` fit this aggregation: attention needs
    /// a query, a signature and at least one value (`k > 2 d`).
    pub fn check_message_dim(&self, k: usize) -> Result<()> {
        if self.aggregation == Aggregation::Attention && k > 0 && k <= 2 * self.attention_dim {
            return Err(EnvError::config(
                "comm.attention_dim",
                format!(
                    "attention messages hold a query and a signature of {d} values each and at least one value: \
                     messages of length {k} need attention_dim < {half}, got {d}",
                    d = self.attention_dim,
                    half = k.div_ceil(2),
                ),
            ));
        }
        Ok(())
    }
}

/// Every parameter of the world. Defaults are the `paper` scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Number of event points along x (map width W). Paper: 40.
    pub width: usize,
    /// Number of event points along y (map height H). Paper: 40.
    pub height: usize,
    /// Number of vehicles N. Paper: 12.
    pub num_vehicles: usize,
    /// Maximum speed S_max in grid units per step. Paper: 2.
    pub max_speed: f32,
    /// Sensing radius l in grid units. Paper: 2.
    pub sensing_radius: f32,
    /// Battery capacity b_max. Paper: 40.
    pub battery_capacity: f32,
    /// Battery use per unit of speed, beta. Paper: 1.
    pub battery_per_speed: f32,
    /// Battery use per step at any speed, delta_0. Paper: 1.
    pub battery_idle: f32,
    /// Battery gained per step at a station, b_0. Paper: 20.
    pub charge_amount: f32,
    /// A vehicle charges when it ends a step within this distance of a
    /// station. The paper does not say; 1.0 means "at the station's grid
    /// point or next to it", reachable with any speed up to S_max = 2.
    pub charge_radius: f32,
    /// Penalty c for a depleted battery. Paper: 40.
    pub depletion_penalty: f32,
    /// Relaxed (paper's eq. 8, default) or hard (paper's constraint 4).
    pub depletion: Depletion,
    /// Event noise: tau = level + noise_scale * U(0, 1). Paper: 1.
    pub noise_scale: f32,
    /// Simulation steps per hour of the day. The paper does not say; 10
    /// lets a 200-step episode span most of a day.
    pub steps_per_hour: u32,
    /// Hour of the day at step 0. Default "random", so that training sees
    /// every hour; set a fixed hour for controlled experiments.
    pub start_hour: StartHour,
    /// Steps after which an episodic API truncates the (continuing) task.
    /// The paper's task never ends; 200 matches its evaluation period.
    pub episode_steps: u32,
    /// Charging stations as (x, y) grid coordinates. Paper: (8,32), (32,8),
    /// (8,8), (32,32), (20,20). Ignored when `random_stations > 0`.
    pub stations: Vec<[f32; 2]>,
    /// When positive, place this many stations uniformly at random on grid
    /// points, drawn from `map.seed` (the paper's scale experiment: 16).
    pub random_stations: usize,
    /// How unit-box actions become (speed, angle): `cartesian` (a velocity,
    /// seam-free; the default since v1) or `polar` (the paper's projection).
    pub action_mapping: ActionMapping,
    /// Share of the speed range that stands still: a speed share s in
    /// [0, 1] (|u| for `cartesian`) moves at S_max max(0, (s - z) / (1 - z)),
    /// so every action within z of standing still stands still and S_max
    /// stays reachable. Not in the paper. A deterministic actor can only
    /// stand still at one point of its output space, and exploration noise
    /// around that point always moves it; a zone makes standing still a
    /// region that noise and gradients can find. 0 (none) keeps the v1
    /// dynamics; measured in docs/ablations.md.
    pub action_deadzone: f32,
    /// `reserve`: replace every move after which a vehicle could not reach
    /// a station before its battery runs dry by the move to its nearest
    /// station, so that no vehicle ever depletes ([`crate::shield`] states
    /// the guarantee and what it assumes). Default `none` (the paper: a flat
    /// battery is only priced by `depletion_penalty`).
    pub shield: Shield,
    /// Scale of the observed offset to the nearest station: (dx, dy) /
    /// `station_offset_cells`, clipped to [-1, 1]. 0 divides by the map's
    /// sides (W - 1, H - 1) instead (v0 observations), which makes a station
    /// 3 cells away an input of about 0.08 on the paper's map. Default 8
    /// (since v1): a full battery lasts 13 to 40 steps, so the stations that
    /// matter are within a few cells, and a station within charging reach is
    /// an input of about 0.1 or more.
    pub station_offset_cells: f32,
    /// What the observed event patch shows: `share` (tau_e / k, the reward's
    /// terms, so a vehicle sees when others crowd its spot; the default since
    /// v1) or `intensity` (tau_e, v0).
    pub patch_values: PatchValues,
    /// Fourier features of the position appended to the observation:
    /// sin and cos of 2^k pi x and 2^k pi y (x, y the observed position in
    /// [-1, 1]) for k = 0 .. K-1, 4 K values. A position given as two
    /// numbers makes a map-shaped value hard to learn (networks fit smooth
    /// functions first); with these, which spots are bright is an easy
    /// function of the input. Not in the paper. 0 (none) keeps the v1
    /// observation; measured in docs/ablations.md.
    pub position_features: usize,
    /// Append a one-hot of the vehicle's index (N values) to the
    /// observation. With one policy shared by every vehicle (as the paper
    /// does), vehicles that see the same thing act alike; an index lets
    /// the policy give them different roles (e.g. different spots), as
    /// MAPPO's agent-id input does. Not in the paper; default off (v1),
    /// measured in docs/ablations.md.
    pub agent_id: bool,
    /// Append the hour of the day to the observation, as sin and cos of
    /// 2 pi h / 24 (2 values). Events follow an hourly profile and an
    /// episode starts at a random hour, but the observation has no clock:
    /// a vehicle can only infer the hour from the levels in its patch. Not
    /// in the paper; default off (v1).
    pub hour_features: bool,
    /// Append the battery's slack (1 value): (b - reserve(d)) / b_max,
    /// clipped to [-1, 1], where reserve(d) is the battery the battery
    /// shield requires at distance d from the nearest station
    /// ([`crate::shield::reserve`]). The observation holds the battery and
    /// a clipped offset to the station, from which a policy must learn a
    /// nonlinear budget; with 128 vehicles the learners run dry on about 5%
    /// of their steps. Not in the paper; default off (v1): with it the
    /// reward was level at 128 and at 12 vehicles on both maps (3 seeds,
    /// docs/ablations.md, "128 vehicles").
    pub battery_slack: bool,
    /// Append the fleet's map of what it has sensed (G x G values, G this
    /// field): the map cut into G x G cells, each holding the mean
    /// intensity (in the patch's units, tau / (MAX_LEVEL + noise_scale)) of
    /// the points the fleet covered in it at the latest step it covered
    /// any, and 0 before the fleet has been there in the episode. Every
    /// vehicle receives the same map, as from a server that collects the
    /// fleet's readings and broadcasts them back. A vehicle sees only its
    /// 5 x 5 patch, so where the events are beyond it is what the map
    /// oracle knows and the learners do not. Not in the paper; default 0
    /// (off, v1): with it the best settings lost reward on Vienna (19.10
    /// with G = 4, 17.13 with G = 8, against 19.97) and were level on the
    /// procedural map (3 seeds, docs/ablations.md, "The fleet's seen map").
    pub seen_map: usize,
    /// Append the vehicle's own recent path (2 K values, K this field):
    /// for each of the last K steps, k = 1 .. K, the offset from where it
    /// is now to where it was k steps ago, (p(t-k) - p(t)) / (k S_max),
    /// clipped to [-1, 1]; before the episode's first K steps the missing
    /// positions are the start position. The observation holds only the
    /// last move; a path lets a policy that sees a 5 x 5 patch tell a spot
    /// it circles from one it passes, and the learners keep moving where
    /// the map oracle parks. Not in the paper; default 0 (off, v1): with
    /// R = 4 the best settings gained 0.44 on the procedural map and lost
    /// 0.69 on Vienna (3 seeds, docs/ablations.md, "The vehicle's recent
    /// path").
    pub recent_path: usize,
    /// How the event map is built.
    pub map: MapConfig,
    /// The message channel.
    pub comm: CommConfig,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// Names accepted by [`WorldConfig::scenario`].
pub const SCENARIOS: [&str; 2] = ["paper", "scale"];

impl WorldConfig {
    /// The paper's main setting (section 6.1): 12 vehicles on 40 x 40.
    pub fn paper() -> Self {
        Self {
            width: 40,
            height: 40,
            num_vehicles: 12,
            max_speed: 2.0,
            sensing_radius: 2.0,
            battery_capacity: 40.0,
            battery_per_speed: 1.0,
            battery_idle: 1.0,
            charge_amount: 20.0,
            charge_radius: 1.0,
            depletion_penalty: 40.0,
            depletion: Depletion::Relaxed,
            noise_scale: 1.0,
            steps_per_hour: 10,
            start_hour: StartHour::Random,
            episode_steps: 200,
            stations: vec![
                [8.0, 32.0],
                [32.0, 8.0],
                [8.0, 8.0],
                [32.0, 32.0],
                [20.0, 20.0],
            ],
            random_stations: 0,
            action_mapping: ActionMapping::Cartesian,
            action_deadzone: 0.0,
            shield: Shield::None,
            station_offset_cells: 8.0,
            patch_values: PatchValues::Share,
            position_features: 0,
            agent_id: false,
            hour_features: false,
            battery_slack: false,
            seen_map: 0,
            recent_path: 0,
            map: MapConfig::default(),
            comm: CommConfig::default(),
        }
    }

    /// The paper's scalability setting: 128 vehicles on 80 x 80 with 16
    /// randomly placed stations.
    pub fn scale() -> Self {
        Self {
            width: 80,
            height: 80,
            num_vehicles: 128,
            stations: Vec::new(),
            random_stations: 16,
            ..Self::paper()
        }
    }

    /// A named scenario (`paper` or `scale`).
    pub fn scenario(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "scale" => Ok(Self::scale()),
            other => Err(EnvError::config(
                "scenario",
                format!("unknown scenario `{other}`; expected one of {SCENARIOS:?}"),
            )),
        }
    }

    /// Builds a config from a JSON-like tree: an optional `scenario` key picks
    /// the base, every other key overrides that base field by field (the
    /// file layer of [`ConfigLayers`] alone).
    pub fn from_value(v: Value) -> Result<Self> {
        ConfigLayers {
            file: Some(v),
            ..ConfigLayers::default()
        }
        .resolve()
        .map(ValidConfig::into_inner)
    }

    /// Parses TOML text (see [`WorldConfig::from_value`]).
    pub fn from_toml_str(text: &str) -> Result<Self> {
        Self::from_value(toml_to_value(text)?)
    }

    /// Parses JSON text (see [`WorldConfig::from_value`]).
    pub fn from_json_str(text: &str) -> Result<Self> {
        ValidConfig::from_json_str(text).map(ValidConfig::into_inner)
    }

    /// Reads a `.toml` or `.json` file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let limit = crate::files::CONFIG_FILE_LIMIT;
        let text = crate::files::read_text_limited(path, limit).map_err(|source| EnvError::Io {
            action: "could not read config file",
            path: path.to_path_buf(),
            source,
        })?;
        match path.extension().and_then(|e| e.to_str()) {
            Some("json") => Self::from_json_str(&text),
            _ => Self::from_toml_str(&text),
        }
    }

    /// The config as a JSON tree (the form overrides are applied to).
    pub fn to_value(&self) -> Value {
        serde_json::to_value(self).expect("WorldConfig always serialises")
    }

    /// The config as TOML text, every field written out.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("WorldConfig always serialises to TOML")
    }

    /// Sets one dotted key (e.g. `comm.dropout`) from text written as a TOML
    /// value (`0.1`, `"hard"`, `[[1,2]]`; a bare word is taken as a string),
    /// then re-validates the whole config.
    pub fn set(&mut self, key: &str, value: &str) -> Result<()> {
        self.set_value(key, parse_override_value(key, value)?)
    }

    /// Sets one dotted key to a JSON value, then re-validates.
    /// On an error the config is left as it was.
    pub fn set_value(&mut self, key: &str, value: Value) -> Result<()> {
        let mut cfg = self.clone();
        cfg.set_value_unvalidated(key, value)?;
        cfg.validate()?;
        *self = cfg;
        Ok(())
    }

    /// Applies `key=value` overrides in order and validates once, after the
    /// last: fields that must agree (`map.source` and `map.path`) may then
    /// be set in any order.
    pub fn set_all<K: AsRef<str>, V: AsRef<str>>(&mut self, sets: &[(K, V)]) -> Result<()> {
        let mut cfg = self.clone();
        for (k, v) in sets {
            let (k, v) = (k.as_ref(), v.as_ref());
            cfg.set_value_unvalidated(k, parse_override_value(k, v)?)?;
        }
        cfg.validate()?;
        *self = cfg;
        Ok(())
    }

    /// Whether `key` is one of [`WorldConfig::keys`] or a table above some
    /// of them (`comm`).
    pub fn is_key(key: &str) -> bool {
        let table = format!("{key}.");
        Self::keys()
            .iter()
            .any(|k| k == key || k.starts_with(&table))
    }

    /// Sets one dotted key (types checked, ranges not: see [`WorldConfig::set_all`]).
    pub fn set_value_unvalidated(&mut self, key: &str, value: Value) -> Result<()> {
        let mut tree = self.to_value();
        let mut node = &mut tree;
        let parts: Vec<&str> = key.split('.').collect();
        for (depth, part) in parts.iter().enumerate() {
            let known = node
                .as_object()
                .map(|o| o.contains_key(*part))
                .unwrap_or(false);
            if !known {
                let keys = Self::keys();
                return Err(EnvError::ConfigParse(format!(
                    "unknown config key `{key}`{}; known keys: {}",
                    did_you_mean(key, &keys),
                    keys.join(", ")
                )));
            }
            node = &mut node[*part];
            if depth + 1 == parts.len() {
                *node = value.clone();
            }
        }
        *self = serde_json::from_value(tree)
            .map_err(|e| EnvError::ConfigParse(format!("`{key}`: {e}")))?;
        Ok(())
    }

    /// Every settable dotted key, sorted.
    pub fn keys() -> Vec<String> {
        let mut out = Vec::new();
        collect_keys(&Self::paper().to_value(), "", &mut out);
        out
    }

    /// Checks every field; the error names the first bad field and its range.
    pub fn validate(&self) -> Result<()> {
        fn finite_in(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(EnvError::config(
                    field,
                    format!("expected a finite number in [{lo}, {hi}], got {v}"),
                ))
            }
        }
        fn positive(field: &str, v: f64, hi: f64) -> Result<()> {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(EnvError::config(
                    field,
                    format!("expected a finite number in (0, {hi}], got {v}"),
                ))
            }
        }
        fn int_in(field: &str, v: u64, lo: u64, hi: u64) -> Result<()> {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(EnvError::config(
                    field,
                    format!("expected an integer in [{lo}, {hi}], got {v}"),
                ))
            }
        }
        int_in("width", self.width as u64, 2, 2048)?;
        int_in("height", self.height as u64, 2, 2048)?;
        int_in("num_vehicles", self.num_vehicles as u64, 1, 4096)?;
        positive("max_speed", self.max_speed as f64, 1e3)?;
        positive("sensing_radius", self.sensing_radius as f64, 16.0)?;
        positive("battery_capacity", self.battery_capacity as f64, 1e9)?;
        finite_in("battery_per_speed", self.battery_per_speed as f64, 0.0, 1e9)?;
        finite_in("battery_idle", self.battery_idle as f64, 0.0, 1e9)?;
        finite_in("charge_amount", self.charge_amount as f64, 0.0, 1e9)?;
        finite_in("charge_radius", self.charge_radius as f64, 0.0, 1e6)?;
        finite_in("depletion_penalty", self.depletion_penalty as f64, 0.0, 1e9)?;
        finite_in("noise_scale", self.noise_scale as f64, 0.0, 1e6)?;
        finite_in("action_deadzone", self.action_deadzone as f64, 0.0, 0.95)?;
        if self.shield == Shield::Reserve && self.charge_amount < self.battery_idle {
            return Err(EnvError::config(
                "shield",
                format!(
                    "\"reserve\" needs charge_amount >= battery_idle (a vehicle standing at a station must not drain), got {} < {}",
                    self.charge_amount, self.battery_idle
                ),
            ));
        }
        finite_in(
            "station_offset_cells",
            self.station_offset_cells as f64,
            0.0,
            1e6,
        )?;
        int_in("steps_per_hour", self.steps_per_hour as u64, 1, 1_000_000)?;
        int_in(
            "episode_steps",
            self.episode_steps as u64,
            1,
            u32::MAX as u64 / 2,
        )?;
        int_in(
            "random_stations",
            self.random_stations as u64,
            0,
            MAX_STATIONS as u64,
        )?;
        int_in(
            "stations",
            self.stations.len() as u64,
            0,
            MAX_STATIONS as u64,
        )?;
        int_in("position_features", self.position_features as u64, 0, 12)?;
        int_in(
            "seen_map",
            self.seen_map as u64,
            0,
            self.width.min(self.height).min(16) as u64,
        )?;
        int_in("recent_path", self.recent_path as u64, 0, 16)?;
        if self.random_stations == 0 {
            if self.stations.is_empty() {
                return Err(EnvError::config(
                    "stations",
                    "expected at least one station (or random_stations > 0), got an empty list",
                ));
            }
            let (w, h) = ((self.width - 1) as f32, (self.height - 1) as f32);
            for (k, s) in self.stations.iter().enumerate() {
                let inside = s.iter().all(|c| c.is_finite())
                    && (0.0..=w).contains(&s[0])
                    && (0.0..=h).contains(&s[1]);
                if !inside {
                    return Err(EnvError::config(
                        format!("stations[{k}]"),
                        format!("expected a point inside [0, {w}] x [0, {h}], got {s:?}"),
                    ));
                }
            }
        }
        let m = &self.map;
        int_in("map.centres", m.centres as u64, 1, 16)?;
        finite_in("map.centre_lat", m.centre_lat, -90.0, 90.0)?;
        finite_in("map.centre_lon", m.centre_lon, -180.0, 180.0)?;
        positive("map.side_km", m.side_km, 1e4)?;
        finite_in("map.weight_local", m.weight_local, 0.0, 1e6)?;
        finite_in("map.weight_main", m.weight_main, 0.0, 1e6)?;
        finite_in("map.weight_federal", m.weight_federal, 0.0, 1e6)?;
        if m.weight_local + m.weight_main + m.weight_federal <= 0.0 {
            return Err(EnvError::config(
                "map.weight_local",
                "expected at least one street-class weight above 0, got all 0",
            ));
        }
        if m.hourly_profile.len() != 24 {
            return Err(EnvError::config(
                "map.hourly_profile",
                format!("expected 24 values, got {}", m.hourly_profile.len()),
            ));
        }
        for (h, &p) in m.hourly_profile.iter().enumerate() {
            finite_in(&format!("map.hourly_profile[{h}]"), p, 0.0, 1e6)?;
        }
        if m.hourly_profile.iter().all(|&p| p == 0.0) {
            return Err(EnvError::config(
                "map.hourly_profile",
                "expected at least one positive hour, got all 0",
            ));
        }
        if m.path.len() > MAX_PATH_BYTES {
            return Err(EnvError::config(
                "map.path",
                format!(
                    "expected a file path of at most {MAX_PATH_BYTES} bytes, got {} bytes",
                    m.path.len()
                ),
            ));
        }
        if m.source == MapSource::Procedural && !m.path.is_empty() {
            // Regression: the path was ignored without a word, so a user who
            // forgot `map.source` trained on the procedural city.
            return Err(EnvError::config(
                "map.path",
                format!(
                    "is `{}` but map.source is procedural, which reads no file; set map.source to street_graph (a .csv) or file (a saved .json), or leave map.path empty",
                    m.path
                ),
            ));
        }
        if matches!(m.source, MapSource::StreetGraph | MapSource::File) && m.path.is_empty() {
            return Err(EnvError::config(
                "map.path",
                format!(
                    "the `{:?}` map source needs a file path, got none",
                    m.source
                ),
            ));
        }
        positive("comm.range", self.comm.range as f64, 1e9)?;
        if !(1..=64).contains(&self.comm.attention_dim) {
            return Err(EnvError::config(
                "comm.attention_dim",
                format!(
                    "expected an integer in [1, 64], got {}",
                    self.comm.attention_dim
                ),
            ));
        }
        let p = self.comm.dropout;
        if !(p.is_finite() && (0.0..1.0).contains(&p)) {
            return Err(EnvError::config(
                "comm.dropout",
                format!("expected a probability in [0, 1), got {p}"),
            ));
        }
        Ok(())
    }
}

/// Reads the text of a `--set key=value` override as a TOML value (`0.1`,
/// `"hard"`, `[[1, 2]]`); text that is no TOML value (a bare word) is
/// taken as a string. Shared by every config that takes overrides.
pub fn parse_override_value(key: &str, value: &str) -> Result<Value> {
    // Regression: `--set 'rho=0.3<newline>hidden=7'` parsed as two TOML
    // lines, and everything after the first was dropped without a word.
    if value.contains(['\n', '\r']) {
        return Err(EnvError::config(
            key,
            format!(
                "the value {value:?} holds a line break; expected one value on one line (give each key its own --set)"
            ),
        ));
    }
    match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut t) => {
            let v = t.remove("v").unwrap_or(toml::Value::String(value.into()));
            // Regression: `--set x=nan` said `invalid type: null` (JSON has no NaN).
            if first_non_finite(&v, "").is_some() {
                return Err(EnvError::config(
                    key,
                    format!("expected a finite number, got `{value}`"),
                ));
            }
            serde_json::to_value(v).map_err(|e| EnvError::ConfigParse(e.to_string()))
        }
        // Regression: an integer beyond i64 fell through as a string and
        // was reported as `invalid type: string`.
        Err(_)
            if !value.is_empty()
                && value
                    .trim_start_matches('-')
                    .bytes()
                    .all(|b| b.is_ascii_digit()) =>
        {
            Err(EnvError::config(
                key,
                format!("`{value}` is out of range (at most {})", i64::MAX),
            ))
        }
        Err(_) => Ok(Value::String(value.to_string())),
    }
}

/// Parses TOML config text into a JSON tree, refusing NaN and infinite
/// numbers by their dotted key (JSON cannot hold them: they would turn into
/// `null` and be reported as a type error without the field's name).
pub fn toml_to_value(text: &str) -> Result<Value> {
    let table: toml::Table =
        toml::from_str(text).map_err(|e| EnvError::ConfigParse(e.to_string()))?;
    let tree = toml::Value::Table(table);
    if let Some(key) = first_non_finite(&tree, "") {
        return Err(EnvError::config(
            key,
            "expected a finite number, got nan or inf",
        ));
    }
    serde_json::to_value(tree).map_err(|e| EnvError::ConfigParse(e.to_string()))
}

/// The dotted key of the first NaN or infinite float in `v`, if any.
fn first_non_finite(v: &toml::Value, prefix: &str) -> Option<String> {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        toml::Value::Float(x) if !x.is_finite() => Some(prefix.to_string()),
        toml::Value::Table(t) => t.iter().find_map(|(k, c)| first_non_finite(c, &join(k))),
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, c)| first_non_finite(c, &format!("{prefix}[{i}]"))),
        _ => None,
    }
}

/// A world config that has passed [`WorldConfig::validate`]: what the
/// config entry ([`ConfigLayers::resolve`]) returns and what builds worlds
/// ([`crate::World::from_valid`], [`crate::VecWorld`], the execution phase)
/// without checking again, so a front end validates a config once however
/// many worlds and episodes it builds from it. Read it as a `WorldConfig`
/// (it derefs to one); change it by taking it out ([`ValidConfig::into_inner`])
/// and validating again.
#[derive(Clone, Debug, PartialEq)]
pub struct ValidConfig(WorldConfig);

impl ValidConfig {
    /// A JSON override tree over the defaults (and its `scenario`), layered
    /// and validated once (see [`WorldConfig::from_value`]).
    pub fn from_json_str(text: &str) -> Result<Self> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| EnvError::ConfigParse(e.to_string()))?;
        ConfigLayers {
            file: Some(v),
            ..ConfigLayers::default()
        }
        .resolve()
    }

    /// The config itself, to change it (then [`WorldConfig::validated`] again).
    pub fn into_inner(self) -> WorldConfig {
        self.0
    }
}

impl std::ops::Deref for ValidConfig {
    type Target = WorldConfig;
    fn deref(&self) -> &WorldConfig {
        &self.0
    }
}

impl WorldConfig {
    /// Checks every field ([`WorldConfig::validate`]) and returns the config
    /// as a [`ValidConfig`].
    pub fn validated(self) -> Result<ValidConfig> {
        self.validate()?;
        Ok(ValidConfig(self))
    }
}

/// Overwrites `base` with `over`, recursing into tables.
/// The one order in which every front end (`concomm`, `rollout`, the
/// Python package) builds a world config: the defaults, then the scenario,
/// then the config file's keys, then the front end's own flags (such as
/// `--map`), then `--set` overrides, validated once after the last layer
/// (so keys that must agree, like `map.source` and `map.path`, may come
/// from different layers or in any order).
#[derive(Clone, Debug, Default)]
pub struct ConfigLayers {
    /// The scenario named by a flag or an argument. `None`: the file's
    /// `scenario` key, else `paper`. Naming one scenario while the file
    /// names another is an error (neither silently wins).
    pub scenario: Option<String>,
    /// The config file's world table (it may carry a `scenario` key).
    pub file: Option<Value>,
    /// A front end's flags, as dotted keys with their values.
    pub flags: Vec<(String, Value)>,
    /// `--set KEY=VALUE` overrides, the value written as TOML.
    pub sets: Vec<(String, String)>,
}

impl ConfigLayers {
    /// Applies the layers in order and validates the result once.
    pub fn resolve(self) -> Result<ValidConfig> {
        let mut file = self
            .file
            .unwrap_or_else(|| Value::Object(Default::default()));
        let obj = file
            .as_object_mut()
            .ok_or_else(|| EnvError::ConfigParse("expected a table of config keys".into()))?;
        let file_scenario = match obj.remove("scenario") {
            None => None,
            Some(Value::String(s)) => Some(s),
            Some(other) => {
                return Err(EnvError::config(
                    "scenario",
                    format!("expected a scenario name string, got {other}"),
                ))
            }
        };
        let name = match (self.scenario, file_scenario) {
            (Some(given), Some(in_file)) if given != in_file => {
                // Regression: concomm kept only the file's [world.map] under
                // --scenario, and rollout let the file's scenario win.
                return Err(EnvError::config(
                    "scenario",
                    format!("scenario `{given}` was named, but the config file says scenario = \"{in_file}\": give one of them"),
                ));
            }
            (given, in_file) => given.or(in_file).unwrap_or_else(|| "paper".into()),
        };
        let mut merged = WorldConfig::scenario(&name)?.to_value();
        merge(&mut merged, file);
        let mut cfg: WorldConfig =
            serde_json::from_value(merged).map_err(|e| EnvError::ConfigParse(e.to_string()))?;
        for (key, value) in self.flags {
            cfg.set_value_unvalidated(&key, value)?;
        }
        // The `--set` layer, then the one validation of every layer.
        cfg.set_all(&self.sets)?;
        Ok(ValidConfig(cfg))
    }
}

fn merge(base: &mut Value, over: Value) {
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// Every leaf of a config tree with its dotted key (tables are walked,
/// arrays are leaves).
pub fn collect_leaves(v: &Value, prefix: &str, out: &mut Vec<(String, Value)>) {
    if let Value::Object(o) = v {
        for (k, child) in o {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if child.is_object() {
                collect_leaves(child, &key, out);
            } else {
                out.push((key, child.clone()));
            }
        }
    }
}

fn collect_keys(v: &Value, prefix: &str, out: &mut Vec<String>) {
    let mut leaves = Vec::new();
    collect_leaves(v, prefix, &mut leaves);
    out.extend(leaves.into_iter().map(|(key, _)| key));
}

/// `"; did you mean `X`?"` for the candidate nearest to a mistyped `key`
/// (Damerau-Levenshtein distance at most 2, or a third of the key's length
/// for long keys), or nothing when none is near.
pub fn did_you_mean<S: AsRef<str>>(key: &str, candidates: &[S]) -> String {
    let limit = (key.chars().count() / 3).max(2);
    candidates
        .iter()
        .map(|c| (strsim::damerau_levenshtein(key, c.as_ref()), c.as_ref()))
        .filter(|&(d, _)| d <= limit)
        .min_by_key(|&(d, c)| (d, c.len()))
        .map(|(_, c)| format!("; did you mean `{c}`?"))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_values_and_valid() {
        let c = WorldConfig::default();
        c.validate().unwrap();
        assert_eq!((c.width, c.height, c.num_vehicles), (40, 40, 12));
        assert_eq!((c.max_speed, c.sensing_radius), (2.0, 2.0));
        assert_eq!(
            (c.battery_capacity, c.charge_amount, c.depletion_penalty),
            (40.0, 20.0, 40.0)
        );
        assert_eq!(c.stations.len(), 5);
    }

    #[test]
    fn scale_scenario_has_128_vehicles_and_16_random_stations() {
        let c = WorldConfig::scenario("scale").unwrap();
        assert_eq!((c.width, c.num_vehicles, c.random_stations), (80, 128, 16));
        assert!(WorldConfig::scenario("huge").is_err());
    }

    #[test]
    fn layers_apply_scenario_then_file_then_flags_then_sets() {
        let layers = ConfigLayers {
            scenario: Some("scale".into()),
            file: Some(serde_json::json!({ "width": 50, "comm": { "dropout": 0.25 } })),
            flags: vec![("height".into(), 60.into())],
            sets: vec![("height".into(), "70".into())],
        };
        let cfg = layers.resolve().unwrap();
        assert_eq!(cfg.num_vehicles, 128, "the scenario is the base");
        assert_eq!(cfg.width, 50, "the file overrides the scenario");
        assert_eq!(cfg.comm.dropout, 0.25, "nested file keys merge");
        assert_eq!(cfg.height, 70, "--set comes after the flags");
        // The file's own scenario is used when no other is named ...
        let from_file = ConfigLayers {
            file: Some(serde_json::json!({ "scenario": "scale" })),
            ..ConfigLayers::default()
        };
        assert_eq!(from_file.resolve().unwrap().num_vehicles, 128);
        // ... and a contradicting name is an error, not a silent choice.
        let both = ConfigLayers {
            scenario: Some("paper".into()),
            file: Some(serde_json::json!({ "scenario": "scale" })),
            ..ConfigLayers::default()
        };
        let err = both.resolve().unwrap_err().to_string();
        assert!(err.contains("give one of them"), "{err}");
    }

    #[test]
    fn an_override_with_a_line_break_is_refused_not_cut() {
        for value in ["0.3\nhidden=7", "0.3\r\n", "\"a\nb\""] {
            let err = parse_override_value("rho", value).unwrap_err().to_string();
            assert!(
                err.contains("rho") && err.contains("line break"),
                "{value:?}: {err}"
            );
        }
        assert_eq!(
            parse_override_value("rho", "0.3").unwrap(),
            serde_json::json!(0.3)
        );
    }

    /// Regression: `map.path` with the procedural source was ignored without
    /// a word, and a 100 MB path trained but its checkpoint could not be read.
    #[test]
    fn a_map_path_the_source_ignores_or_too_long_to_store_is_refused() {
        let mut cfg = WorldConfig::paper();
        cfg.map.path = "vienna.csv".into();
        let err = cfg.validate().unwrap_err().to_string();
        assert!(
            err.contains("map.path") && err.contains("procedural"),
            "{err}"
        );
        cfg.map.source = MapSource::StreetGraph;
        cfg.map.path = "x".repeat(MAX_PATH_BYTES + 1);
        let err = cfg.validate().unwrap_err().to_string();
        assert!(
            err.contains("map.path") && err.contains("4097 bytes"),
            "{err}"
        );
    }

    /// Regression: each --set was validated alone, so the README's own
    /// order (`map.source` before `map.path`) failed.
    #[test]
    fn layers_validate_once_after_the_last() {
        for sets in [
            [
                ("map.source", "\"street_graph\""),
                ("map.path", "\"x.csv\""),
            ],
            [
                ("map.path", "\"x.csv\""),
                ("map.source", "\"street_graph\""),
            ],
        ] {
            let cfg = ConfigLayers {
                sets: sets.map(|(k, v)| (k.to_string(), v.to_string())).to_vec(),
                ..ConfigLayers::default()
            }
            .resolve()
            .unwrap();
            assert_eq!(cfg.map.source, MapSource::StreetGraph);
        }
        // A value out of range in any layer is still refused, by name.
        let err = ConfigLayers {
            sets: vec![("max_speed".into(), "-1".into())],
            ..ConfigLayers::default()
        }
        .resolve()
        .unwrap_err()
        .to_string();
        assert!(err.contains("max_speed"), "{err}");
    }

    #[test]
    fn toml_round_trip_keeps_every_field() {
        let mut c = WorldConfig::scale();
        c.start_hour = StartHour::Fixed(7);
        c.comm.receivers = Receivers::Range;
        let back = WorldConfig::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn scenario_key_with_field_overrides() {
        let c = WorldConfig::from_toml_str(
            "scenario = \"scale\"\nnum_vehicles = 64\n[comm]\ndropout = 0.25\n",
        )
        .unwrap();
        assert_eq!((c.width, c.num_vehicles, c.comm.dropout), (80, 64, 0.25));
        assert_eq!(c.comm.receivers, Receivers::All);
    }

    #[test]
    fn a_mistyped_key_gets_the_nearest_one_as_a_suggestion() {
        let mut c = WorldConfig::paper();
        let err = c
            .set_value_unvalidated("comm.rnage", serde_json::json!(3.0))
            .unwrap_err()
            .to_string();
        assert!(err.contains("did you mean `comm.range`?"), "{err}");
        let err = c
            .set_value_unvalidated("wholly_unlike_anything", serde_json::json!(1))
            .unwrap_err()
            .to_string();
        assert!(!err.contains("did you mean"), "{err}");
        assert_eq!(
            did_you_mean("rhoo", &["rho", "tau", "gamma"]),
            "; did you mean `rho`?"
        );
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let err = WorldConfig::from_toml_str("num_vehicels = 3")
            .unwrap_err()
            .to_string();
        assert!(err.contains("num_vehicels"), "{err}");
        let err = WorldConfig::from_toml_str("[comm]\nrange_m = 3")
            .unwrap_err()
            .to_string();
        assert!(err.contains("range_m"), "{err}");
    }

    #[test]
    fn set_parses_values_and_rejects_bad_ones_by_field_name() {
        let mut c = WorldConfig::paper();
        c.set("comm.dropout", "0.5").unwrap();
        c.set("depletion", "hard").unwrap();
        c.set("start_hour", "7").unwrap();
        assert_eq!(c.depletion, Depletion::Hard);
        assert_eq!(c.start_hour, StartHour::Fixed(7));
        let err = c.set("comm.dropout", "1.5").unwrap_err().to_string();
        assert!(
            err.contains("comm.dropout") && err.contains("[0, 1)"),
            "{err}"
        );
        let err = c.set("max_speed", "-1").unwrap_err().to_string();
        assert!(err.contains("max_speed"), "{err}");
        let err = c.set("start_hour", "24").unwrap_err().to_string();
        assert!(err.contains("start_hour"), "{err}");
        let err = c.set("no.such", "1").unwrap_err().to_string();
        assert!(err.contains("unknown config key `no.such`"), "{err}");
        // A failed set leaves the config as it was.
        assert_eq!(c.comm.dropout, 0.5);
    }

    #[test]
    fn every_bad_value_names_its_field() {
        let cases: &[(&str, &str)] = &[
            ("width", "1"),
            ("height", "0"),
            ("num_vehicles", "0"),
            ("sensing_radius", "0"),
            ("battery_capacity", "0"),
            ("battery_per_speed", "-1"),
            ("battery_idle", "nan"),
            ("charge_amount", "-2"),
            ("charge_radius", "inf"),
            ("depletion_penalty", "-1"),
            ("noise_scale", "-0.1"),
            ("steps_per_hour", "0"),
            ("episode_steps", "0"),
            ("stations", "[[100.0, 1.0]]"),
            ("map.centres", "0"),
            ("map.side_km", "0"),
            ("map.centre_lat", "95"),
            ("map.hourly_profile", "[1.0, 2.0]"),
            ("comm.range", "0"),
        ];
        for (key, value) in cases {
            let mut c = WorldConfig::paper();
            let err = c.set(key, value).unwrap_err().to_string();
            let field = key.split('[').next().unwrap_or(key);
            assert!(err.contains(field), "{key}={value}: {err}");
        }
    }

    #[test]
    fn street_graph_without_path_is_rejected() {
        let mut c = WorldConfig::paper();
        let err = c.set("map.source", "street_graph").unwrap_err().to_string();
        assert!(err.contains("map.path"), "{err}");
    }

    #[test]
    fn keys_lists_nested_fields() {
        let keys = WorldConfig::keys();
        assert!(keys.contains(&"comm.dropout".to_string()));
        assert!(keys.contains(&"map.hourly_profile".to_string()));
        assert!(keys.contains(&"num_vehicles".to_string()));
    }

    #[test]
    fn map_names_resolve_in_one_place_and_unknown_ones_are_named() {
        let dir = std::path::Path::new("/data");
        assert_eq!(
            named_map("vienna", dir).unwrap(),
            (
                MapSource::StreetGraph,
                "/data/vienna_street_edges.csv".into()
            )
        );
        assert_eq!(
            named_map("procedural", dir).unwrap(),
            (MapSource::Procedural, String::new())
        );
        assert_eq!(named_map("a/b.csv", dir).unwrap().0, MapSource::StreetGraph);
        assert_eq!(named_map("m.json", dir).unwrap().0, MapSource::File);
        let err = named_map("wien", dir).unwrap_err().to_string();
        assert!(
            err.contains("`wien` names no map") && err.contains("vienna"),
            "{err}"
        );
        for s in [
            MapSource::Procedural,
            MapSource::StreetGraph,
            MapSource::File,
        ] {
            let json = serde_json::to_string(&s).unwrap();
            assert_eq!(json, format!("\"{}\"", s.name()));
        }
    }

    #[test]
    fn the_config_entry_returns_a_validated_config_that_builds_worlds_unchecked() {
        let bad = WorldConfig {
            num_vehicles: 0,
            ..WorldConfig::paper()
        };
        assert!(bad.validated().is_err());
        let valid = ConfigLayers {
            scenario: Some("scale".into()),
            ..ConfigLayers::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(valid.num_vehicles, 128); // reads as a WorldConfig
        let map = std::sync::Arc::new(crate::EventMap::build(&valid).unwrap());
        let a = crate::World::from_valid(valid.clone(), map.clone()).unwrap();
        let b = crate::World::with_map(valid.into_inner(), map).unwrap();
        assert_eq!(a.observations(), b.observations());
    }
}
