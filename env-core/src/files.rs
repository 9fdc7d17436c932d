//! Reading and writing files safely. Every file the project reads (configs,
//! maps, street graphs, checkpoints) goes through [`read_limited`], which
//! refuses what is not a regular file (a pipe would block forever, a device
//! such as `/dev/zero` never ends) and anything over the limit for its kind,
//! before reading a byte. Every run-folder file (maps, metrics,
//! checkpoints, pictures) is written through [`write_atomically`], so a
//! crash or a full disk never leaves a half-written one; pictures are
//! encoded by [`encode_png`].

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::error::{EnvError, Result};

/// The most a config file (TOML or JSON) may hold: 1 MiB. Configs are a few
/// KB; the limit is checked when a config is written into a checkpoint as
/// well, so whatever trains can be read back.
pub const CONFIG_FILE_LIMIT: u64 = 1 << 20;

/// The most a street-graph CSV or a saved map JSON may hold: 256 MiB. The
/// Vienna graph is 0.7 MB; the largest map the config allows (2048 x 2048
/// points, 24 hours, about two bytes per level in JSON) is about 200 MB.
pub const MAP_FILE_LIMIT: u64 = 256 << 20;

/// Reads the whole of `path`, refusing before any read what is not a regular
/// file (a folder, a pipe, a socket or a device) and a file over `limit`
/// bytes. The errors are `io::Error`s, so each caller wraps them with what
/// it was reading.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Error, ErrorKind};
    let meta = std::fs::metadata(path)?;
    if meta.is_dir() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            "it is a folder; expected a regular file",
        ));
    }
    if !meta.is_file() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            "it is not a regular file (a pipe, a socket or a device); expected a regular file",
        ));
    }
    let too_big = |len: u64| {
        Error::new(
            ErrorKind::InvalidData,
            format!("it holds {len} bytes, above the {limit} allowed for this kind of file"),
        )
    };
    if meta.len() > limit {
        return Err(too_big(meta.len()));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // `take` bounds a file that grows while it is read.
    std::fs::File::open(path)?
        .take(limit.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// [`read_limited`] for a text file: the bytes must be UTF-8.
pub fn read_text_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_limited(path, limit)?).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "it is not UTF-8 text (byte {} is not); expected a text file",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// The temporary file [`write_atomically`] writes before renaming it onto
/// `path`: a hidden name in the same folder (a rename is atomic only within
/// one file system), so a leftover from a crash is easy to recognise.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder,
/// fsync, rename onto `path`, fsync of the folder. Readers see the old file
/// or the new one, never a mix; on any error the temporary file is removed
/// and `path` is untouched.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    if path.is_dir() {
        return Err(EnvError::Io {
            action: "cannot write a file over the folder",
            path: path.to_path_buf(),
            source: std::io::Error::other("it is a folder"),
        });
    }
    let tmp = temp_path(path);
    let written = write_and_rename(&tmp, path, bytes);
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp); // best effort: the error that matters is `written`'s
    }
    written
}

/// An `io::Error` of `action` on `p` as an [`EnvError::Io`].
fn io(action: &'static str, p: &Path) -> impl FnOnce(std::io::Error) -> EnvError {
    let path = p.to_path_buf();
    move |source| EnvError::Io {
        action,
        path,
        source,
    }
}

fn write_and_rename(tmp: &Path, path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = std::fs::File::create(tmp).map_err(io("could not create", tmp))?;
    f.write_all(bytes).map_err(io("could not write", tmp))?;
    f.sync_all().map_err(io("could not sync", tmp))?;
    drop(f);
    std::fs::rename(tmp, path).map_err(io("could not rename temp file onto", path))?;
    // The rename itself is durable only once the folder's entry is on disk.
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if let Ok(dir) = std::fs::File::open(folder) {
        let _ = dir.sync_all(); // some file systems refuse fsync on folders; the data is already synced
    }
    Ok(())
}

/// A file written in pieces (a CSV of a long rollout) that appears at its
/// path only on [`AtomicFile::commit`]: the rows stream to a temporary file
/// in the same folder, so memory stays flat however long the run, and a
/// crash or an early error leaves no half-written file (dropping without
/// commit removes the temporary file).
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Starts writing what will become `path`.
    pub fn create(path: &Path) -> Result<Self> {
        let tmp = temp_path(path);
        let file = std::fs::File::create(&tmp).map_err(io("could not create", &tmp))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            out: Some(std::io::BufWriter::new(file)),
        })
    }

    /// Appends `bytes`.
    pub fn write(&mut self, bytes: &[u8]) -> Result<()> {
        match self.out.as_mut() {
            Some(out) => out
                .write_all(bytes)
                .map_err(io("could not write", &self.tmp)),
            None => Ok(()),
        }
    }

    /// Flushes, fsyncs and renames the file into place.
    pub fn commit(mut self) -> Result<()> {
        if let Some(out) = self.out.take() {
            let file = out
                .into_inner()
                .map_err(|e| e.into_error())
                .map_err(io("could not write", &self.tmp))?;
            file.sync_all().map_err(io("could not sync", &self.tmp))?;
        }
        std::fs::rename(&self.tmp, &self.path)
            .map_err(io("could not rename temp file onto", &self.path))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.is_some() {
            let _ = std::fs::remove_file(&self.tmp); // not committed: leave nothing behind
        }
    }
}

/// Encodes an RGB image (`width * height * 3` bytes, row-major, top row
/// first) as a compressed PNG file, with the `png` crate: a learning curve
/// is a few tens of KB instead of the 1 MB of the uncompressed blocks
/// written here before.
pub fn encode_png(width: usize, height: usize, rgb: &[u8]) -> Vec<u8> {
    assert_eq!(
        rgb.len(),
        width * height * 3,
        "encode_png: the image buffer does not match its size"
    );
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width as u32, height as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    // Writing into a Vec of the right size cannot fail.
    let mut writer = encoder.write_header().expect("PNG header into memory");
    writer
        .write_image_data(rgb)
        .expect("PNG data of the checked size into memory");
    writer.finish().expect("PNG end into memory");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The file names in `dir`, sorted.
    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Regression: `concomm eval --checkpoint FIFO` blocked forever and
    /// `--checkpoint /dev/zero` read until memory ran out.
    #[test]
    fn pipes_devices_and_folders_are_refused_before_reading() {
        let dir = scratch("special");
        let fifo = dir.join("pipe");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.is_ok_and(|s| s.success()) {
            let err = read_limited(&fifo, 1 << 20).unwrap_err().to_string();
            assert!(err.contains("not a regular file"), "{err}");
        }
        let err = read_limited(Path::new("/dev/zero"), 1 << 20)
            .unwrap_err()
            .to_string();
        assert!(err.contains("not a regular file"), "{err}");
        let err = read_limited(&dir, 1 << 20).unwrap_err().to_string();
        assert!(err.contains("is a folder"), "{err}");
    }

    #[test]
    fn a_file_over_its_limit_is_refused_with_both_sizes() {
        let dir = scratch("limit");
        let path = dir.join("big.toml");
        std::fs::write(&path, vec![b'a'; 101]).unwrap();
        assert_eq!(read_limited(&path, 101).unwrap().len(), 101);
        let err = read_limited(&path, 100).unwrap_err().to_string();
        assert!(
            err.contains("101 bytes") && err.contains("100 allowed"),
            "{err}"
        );
        std::fs::write(&path, [0xff, 0xfe]).unwrap();
        let err = read_text_limited(&path, 100).unwrap_err().to_string();
        assert!(err.contains("not UTF-8"), "{err}");
    }

    #[test]
    fn writes_then_replaces_a_file_and_leaves_no_temp_file() {
        let dir = scratch("replace");
        let path = dir.join("a.csv");
        write_atomically(&path, b"one").unwrap();
        write_atomically(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        assert_eq!(names(&dir), ["a.csv"]);
    }

    /// Regression: `eval --heatmap DIR` on an existing folder left `DIR..tmp`
    /// one level up.
    #[test]
    fn a_folder_as_target_is_refused_without_a_stray_temp_file() {
        let dir = scratch("folder");
        let target = dir.join("heat");
        std::fs::create_dir(&target).unwrap();
        let err = write_atomically(&target, b"x").unwrap_err().to_string();
        assert!(err.contains("cannot write a file over the folder"), "{err}");
        assert_eq!(names(&dir), ["heat"]);
    }

    #[test]
    fn a_streamed_file_appears_only_when_committed() {
        let dir = scratch("stream");
        let path = dir.join("steps.csv");
        let mut f = AtomicFile::create(&path).unwrap();
        f.write(b"a,b\n").unwrap();
        f.write(b"1,2\n").unwrap();
        assert!(!path.exists(), "visible before commit");
        f.commit().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"a,b\n1,2\n");
        let mut g = AtomicFile::create(&dir.join("dropped.csv")).unwrap();
        g.write(b"x").unwrap();
        drop(g);
        assert_eq!(names(&dir), ["steps.csv"]);
    }

    #[test]
    fn a_failed_write_removes_its_temp_file() {
        let dir = scratch("fail");
        // The rename fails: the target's folder does not exist, nor does the temp file's.
        let err = write_atomically(&dir.join("missing").join("a.csv"), b"x");
        assert!(err.is_err());
        assert!(!temp_path(&dir.join("missing").join("a.csv")).exists());
        assert!(names(&dir).is_empty());
    }

    #[test]
    fn png_decodes_to_the_same_pixels_and_compresses_flat_areas() {
        let (w, h) = (64usize, 40usize);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| ((i / 3) % 7 * 30) as u8).collect();
        let png = encode_png(w, h, &rgb);
        let mut reader = png::Decoder::new(std::io::Cursor::new(&png))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (w as u32, h as u32));
        assert_eq!(&buf[..info.buffer_size()], &rgb[..]);
        let white = encode_png(800, 400, &vec![255; 800 * 400 * 3]);
        assert!(
            white.len() < 20_000,
            "a blank chart is {} bytes",
            white.len()
        );
    }

    #[test]
    fn png_has_signature_and_valid_chunk_crcs() {
        let png = encode_png(2, 1, &[255, 0, 0, 0, 255, 0]);
        assert_eq!(&png[..8], &[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]);
        // IEND with its well-known CRC closes the file.
        assert_eq!(
            &png[png.len() - 8..],
            &[b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82]
        );
    }
}
