//! TensorBoard event files in the run folder, so a run can be watched live
//! (`tensorboard --logdir results/`) with every `metrics.csv` column. One
//! writer for every learner: `concomm train` (learners/src/train.rs) and,
//! through py-env's `_core.EventWriter`, the Python integrations.
//!
//! An event file is a sequence of TFRecords (length, masked CRC-32C of the
//! length, data, masked CRC-32C of the data), each holding one `Event`
//! protocol buffer. We write only three messages of TensorBoard's schema
//! (`Event`, `Summary.Value` with a `simple_value`, `SessionLog`), so they
//! are encoded here by hand, field by field, instead of through a protobuf
//! code generator; the Python test suite reads the files back with
//! TensorBoard's own reader (`tbparse`).
//!
//! Each sitting of a run (the first, and each `--resume`) appends to its own
//! file, `events.out.tfevents.<unix time>.<first step>.<pid>.concomm`: appending is what
//! lets TensorBoard follow a file as it grows. A resumed sitting starts with
//! a `SessionLog START` just past its step, TensorBoard's sign to drop what an
//! earlier sitting logged past that step (the evaluations a kill lost from
//! the checkpoint but not from the event file), so every step appears once.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{EnvError, Result};

/// The start of every event file name (TensorBoard finds files by "tfevents").
pub const FILE_PREFIX: &str = "events.out.tfevents.";

/// The TensorBoard tag of a metrics column: the execution-phase numbers
/// under `eval/`, the training side under `train/`.
pub fn tag(column: &str) -> String {
    const EVAL: [&str; 8] = [
        "sensing",
        "penalty",
        "avg_reward",
        "coverage",
        "charging_share",
        "stations_used",
        "mean_speed",
        "reward_spread",
    ];
    if EVAL.contains(&column) {
        format!("eval/{column}")
    } else {
        format!("train/{column}")
    }
}

/// One sitting's event file, appended to as evaluations come.
pub struct EventWriter {
    path: PathBuf,
    file: std::fs::File,
}

impl EventWriter {
    /// Creates this sitting's file in `dir`; `resumed_at` is the step a
    /// resumed run continues from (`None` for a new run).
    pub fn create(dir: &Path, resumed_at: Option<u64>) -> Result<Self> {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        // TensorBoard reads a folder's files in name order: the time, then
        // the sitting's first step, keep the sittings in order even within
        // one second; the pid keeps two names apart.
        let stem = format!(
            "{FILE_PREFIX}{:010}.{:013}.{}",
            now.as_secs(),
            resumed_at.unwrap_or(0),
            std::process::id()
        );
        // Two sittings of one process within a second (a Python trainer
        // retrained in place) would get one name: the later takes the next
        // free number (regression: the second sitting failed with "File exists").
        let mut k = 0u32;
        let (path, file) = loop {
            let name = if k == 0 {
                format!("{stem}.concomm")
            } else {
                format!("{stem}.{k}.concomm")
            };
            let path = dir.join(name);
            match std::fs::OpenOptions::new()
                .create_new(true)
                .append(true)
                .open(&path)
            {
                Ok(file) => break (path, file),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && k < 1000 => k += 1,
                Err(source) => {
                    return Err(EnvError::Io {
                        action: "could not create the TensorBoard event file",
                        path,
                        source,
                    })
                }
            }
        };
        let mut w = Self { path, file };
        let wall = now.as_secs_f64();
        let mut head = Vec::new();
        event_header(&mut head, wall, 0);
        string_field(&mut head, 3, "brain.Event:2"); // file_version
        w.write_record(&head)?;
        if let Some(step) = resumed_at {
            // TensorBoard keeps, of what came before, the steps below a
            // START's step: the checkpoint's own step stays.
            let mut start = Vec::new();
            event_header(&mut start, wall, step + 1);
            let mut log = Vec::new();
            varint_field(&mut log, 1, 1); // status = START
            bytes_field(&mut start, 7, &log); // session_log (6 is the deprecated log_message)
            w.write_record(&start)?;
        }
        Ok(w)
    }

    /// Appends one evaluation: each `(column, value)` as a scalar at
    /// `step`, tagged by [`tag`].
    pub fn write_scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> Result<()> {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs_f64();
        let mut summary = Vec::new();
        for (column, value) in scalars {
            let mut v = Vec::new();
            string_field(&mut v, 1, &tag(column));
            v.push(0x15); // field 2 (simple_value), 32-bit
            v.extend_from_slice(&(*value as f32).to_le_bytes());
            bytes_field(&mut summary, 1, &v);
        }
        let mut event = Vec::new();
        event_header(&mut event, wall, step);
        bytes_field(&mut event, 5, &summary);
        self.write_record(&event)?;
        // Flushed, not synced: a live view needs the bytes in the file, and
        // metrics.csv (atomic) stays the record that survives a crash.
        self.file.flush().map_err(|source| EnvError::Io {
            action: "could not write the TensorBoard event file",
            path: self.path.clone(),
            source,
        })
    }

    /// The file this sitting writes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write_record(&mut self, data: &[u8]) -> Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        let mut record = Vec::with_capacity(data.len() + 16);
        record.extend_from_slice(&len);
        record.extend_from_slice(&masked_crc(&len).to_le_bytes());
        record.extend_from_slice(data);
        record.extend_from_slice(&masked_crc(data).to_le_bytes());
        self.file.write_all(&record).map_err(|source| EnvError::Io {
            action: "could not write the TensorBoard event file",
            path: self.path.clone(),
            source,
        })
    }
}

/// TFRecord's checksum: CRC-32C, rotated and offset so that a CRC of data
/// holding CRCs stays strong.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn varint_field(out: &mut Vec<u8>, field: u64, v: u64) {
    varint(out, field << 3);
    varint(out, v);
}

fn bytes_field(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
    varint(out, (field << 3) | 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn string_field(out: &mut Vec<u8>, field: u64, s: &str) {
    bytes_field(out, field, s.as_bytes());
}

/// `Event.wall_time` (field 1, double) and `Event.step` (field 2, int64).
fn event_header(out: &mut Vec<u8>, wall: f64, step: u64) {
    out.push(0x09);
    out.extend_from_slice(&wall.to_le_bytes());
    varint_field(out, 2, step);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_and_fields_follow_the_protobuf_encoding() {
        let mut v = Vec::new();
        varint(&mut v, 300);
        assert_eq!(v, [0xac, 0x02]); // the protobuf documentation's example
        let mut f = Vec::new();
        string_field(&mut f, 1, "ab");
        assert_eq!(f, [0x0a, 2, b'a', b'b']);
    }

    #[test]
    fn the_record_checksum_is_tfrecords_masked_crc32c() {
        // CRC-32C of "123456789" is 0xe3069283 (the standard check value).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // TFRecord's mask, ((crc >> 15) | (crc << 17)) + 0xa282ead8, worked by hand.
        assert_eq!(masked_crc(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn a_row_becomes_one_record_per_evaluation_with_every_column() {
        let dir = std::env::temp_dir().join(format!("tb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = EventWriter::create(&dir, Some(200)).unwrap();
        let columns = ["sensing", "avg_reward", "critic_loss"];
        w.write_scalars(
            400,
            &[(columns[0], 14.0), (columns[1], 12.5), (columns[2], 0.3)],
        )
        .unwrap();
        let bytes = std::fs::read(&w.path).unwrap();
        // Walk the records: lengths and checksums must tile the file.
        let (mut at, mut records) = (0, Vec::new());
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            let len_crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
            assert_eq!(len_crc, masked_crc(&bytes[at..at + 8]));
            let data = &bytes[at + 12..at + 12 + len];
            let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
            assert_eq!(crc, masked_crc(data));
            records.push(data.to_vec());
            at += 16 + len;
        }
        assert_eq!(records.len(), 3, "file version, session start, one row");
        let row_event = &records[2];
        let text = String::from_utf8_lossy(row_event);
        for column in columns {
            assert!(text.contains(&tag(column)), "{column} missing");
        }
        assert!(text.contains("eval/avg_reward") && text.contains("train/critic_loss"));
        let needle = 12.5f32.to_le_bytes();
        assert!(row_event.windows(4).any(|w| w == needle));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn two_sittings_of_one_process_in_one_second_get_two_files() {
        let dir = std::env::temp_dir().join(format!("tb-twice-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let a = EventWriter::create(&dir, None).unwrap();
        let b = EventWriter::create(&dir, None).unwrap();
        assert_ne!(a.path(), b.path());
        assert!(b.path().to_string_lossy().ends_with(".concomm"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
