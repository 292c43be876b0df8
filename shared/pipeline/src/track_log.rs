//! The durable, bounded track log (issue 11, "Durable, bounded outputs"): [`RotatingFile`], a
//! `std::io::Write` that buffers in memory, writes the buffer out at each `flush()` (the writer
//! owns the cadence: the tracker node flushes after whole lines, at least once per its
//! `flush_interval_ns`, at most [`MAX_FLUSH_INTERVAL_MS`]), and
//! rotates at a flush when the live file exceeds [`RotationSettings::max_bytes`] or is older than
//! [`RotationSettings::max_age_s`]: `tracks_<run>.csv` → `.csv.1` → `.csv.2` …, keeping the
//! newest [`RotationSettings::keep`] rotated files. Every file starts with the CSV header. The
//! lines themselves (header, columns, number format) and their reader are
//! `roadfuse_data::track_record`'s; this file only stores them.
//!
//! What a crash loses: a SIGKILL loses what was written since the last flush (at most one flush
//! interval), never a line already flushed, and leaves no torn line as long as the writer
//! flushes after whole lines (the buffer only ever reaches the file at a flush, or, when it
//! fills, up to its last complete line). A power loss may also lose what the kernel had not
//! written yet, unless [`RotationSettings::sync_on_flush`] is on.
//!
//! Steady state allocates nothing: the buffer is allocated once at creation, and a single write
//! larger than the buffer goes straight to the file. Rotation (rare) allocates.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use roadfuse_runtime::clock::monotonic_ns;
use serde::Deserialize;

/// Smallest accepted non-zero [`RotationSettings::max_bytes`]: 64 KiB.
pub const MIN_MAX_BYTES: u64 = 64 * 1024;
/// Smallest accepted [`RotationSettings::buffer_bytes`]: 4 KiB.
pub const MIN_BUFFER_BYTES: usize = 4 * 1024;
/// Longest flush interval a writer of this log may use (what a SIGKILL can lose): 60 s; the
/// tracker checks its `--flush-interval-ms` against it.
pub const MAX_FLUSH_INTERVAL_MS: u64 = 60_000;
/// Smallest accepted non-zero [`RotationSettings::max_age_s`]: 1 s.
pub const MIN_MAX_AGE_S: f64 = 1.0;

/// How the track log is flushed, rotated and retained (`[track_log]` of a configuration file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotationSettings {
    /// Rotate at the first flush after the live file exceeds this many bytes (0: never by
    /// size; otherwise at least [`MIN_MAX_BYTES`]).
    pub max_bytes: u64,
    /// Rotate at the first flush after the live file has been open this long, s (0: never by
    /// age; otherwise at least [`MIN_MAX_AGE_S`]).
    pub max_age_s: f64,
    /// Rotated files kept besides the live one (`.1` newest … `.keep` oldest), at least 1; so
    /// the log takes at most about `(keep + 1) · max_bytes` on disk.
    pub keep: usize,
    /// In-memory buffer, bytes, allocated once (at least [`MIN_BUFFER_BYTES`]).
    pub buffer_bytes: usize,
    /// Also `fsync` the data at every flush (survives a power loss; costs a disk round trip).
    pub sync_on_flush: bool,
}

impl Default for RotationSettings {
    fn default() -> Self {
        Self {
            max_bytes: 256 * 1024 * 1024,
            max_age_s: 0.0,
            keep: 8,
            buffer_bytes: 1024 * 1024,
            sync_on_flush: false,
        }
    }
}

impl RotationSettings {
    /// Every problem of these settings at once, each naming its field (`where_` prefixes each,
    /// e.g. the file and table).
    pub fn problems(&self, where_: &str) -> Vec<String> {
        let mut out = Vec::new();
        if self.max_bytes != 0 && self.max_bytes < MIN_MAX_BYTES {
            out.push(format!(
                "{where_}max_bytes = {}: must be 0 (no rotation by size) or at least {MIN_MAX_BYTES}",
                self.max_bytes
            ));
        }
        if !self.max_age_s.is_finite()
            || self.max_age_s < 0.0
            || (self.max_age_s > 0.0 && self.max_age_s < MIN_MAX_AGE_S)
        {
            out.push(format!(
                "{where_}max_age_s = {}: must be 0 (no rotation by age) or at least {MIN_MAX_AGE_S} s",
                self.max_age_s
            ));
        }
        if self.keep < 1 {
            out.push(format!(
                "{where_}keep = {}: at least 1 rotated file must be kept",
                self.keep
            ));
        }
        if self.buffer_bytes < MIN_BUFFER_BYTES {
            out.push(format!(
                "{where_}buffer_bytes = {}: must be at least {MIN_BUFFER_BYTES}",
                self.buffer_bytes
            ));
        }
        out
    }

    /// `Ok` or every problem ([`RotationSettings::problems`]) in one error.
    pub fn validate(&self) -> Result<(), TrackLogError> {
        let problems = self.problems("track_log.");
        if problems.is_empty() {
            Ok(())
        } else {
            Err(TrackLogError::Settings(problems))
        }
    }
}

/// Why a [`RotatingFile`] could not be created.
#[derive(Debug, thiserror::Error)]
pub enum TrackLogError {
    /// The settings are invalid (every problem listed).
    #[error("track log settings: {}", .0.join("; "))]
    Settings(Vec<String>),
    /// The file system refused.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: io::Error,
    },
}

/// A buffered, rotating file of whole lines; see the module documentation.
#[derive(Debug)]
pub struct RotatingFile {
    path: PathBuf,
    header: Vec<u8>,
    settings: RotationSettings,
    file: File,
    /// Bytes in the live file (header included).
    file_bytes: u64,
    /// Bytes written to the live file after its header.
    data_bytes: u64,
    /// When the live file was opened, CLOCK_MONOTONIC ns.
    opened_mono_ns: i64,
    /// Pending bytes; capacity `settings.buffer_bytes`, never grown.
    buf: Vec<u8>,
    rotations: u64,
}

impl RotatingFile {
    /// Creates the live file at `path` starting with `header` (a line terminator is added if it
    /// has none). An existing non-empty file at `path` (an earlier run, a restarted tracker) is
    /// rotated away first, so nothing is overwritten.
    pub fn create(
        path: &Path,
        header: &str,
        settings: RotationSettings,
    ) -> Result<Self, TrackLogError> {
        settings.validate()?;
        let mut header = header.as_bytes().to_vec();
        if !header.ends_with(b"\n") {
            header.push(b'\n');
        }
        let existing = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        if existing > 0 {
            shift(path, settings.keep).map_err(|source| TrackLogError::Io {
                path: path.display().to_string(),
                source,
            })?;
        }
        let now = monotonic_ns();
        let (file, file_bytes) = open_live(path, &header).map_err(|source| TrackLogError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Ok(Self {
            path: path.to_owned(),
            buf: Vec::with_capacity(settings.buffer_bytes),
            header,
            settings,
            file,
            file_bytes,
            data_bytes: 0,
            opened_mono_ns: now,
            rotations: 0,
        })
    }

    /// The live file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The `n`th rotated file (`n` = 1 is the newest): `<path>.<n>`.
    pub fn rotated_path(&self, n: usize) -> PathBuf {
        numbered(&self.path, n)
    }

    /// Rotations done since creation (not counting the one of an existing file at creation).
    pub fn rotations(&self) -> u64 {
        self.rotations
    }

    /// Bytes waiting for the next flush.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// The settings in force.
    pub fn settings(&self) -> &RotationSettings {
        &self.settings
    }

    /// [`Write::flush`] with the time given (CLOCK_MONOTONIC ns; `flush` uses the clock): writes
    /// the buffer out, then rotates if the live file is over [`RotationSettings::max_bytes`] or
    /// older than [`RotationSettings::max_age_s`] (and holds at least one line).
    ///
    /// # Errors
    /// Any I/O error, naming the file. The buffer is kept when it could not be written.
    pub fn flush_at(&mut self, now_mono_ns: i64) -> io::Result<()> {
        if !self.buf.is_empty() {
            let written = self.file.write_all(&self.buf);
            self.note_written(self.buf.len(), written)?;
            self.buf.clear();
        }
        if self.settings.sync_on_flush {
            self.file.sync_data().map_err(|e| self.named(e))?;
        }
        let by_size = self.settings.max_bytes > 0 && self.file_bytes > self.settings.max_bytes;
        let by_age = self.settings.max_age_s > 0.0
            && (now_mono_ns.saturating_sub(self.opened_mono_ns) as f64)
                >= self.settings.max_age_s * 1e9;
        if self.data_bytes > 0 && (by_size || by_age) {
            self.rotate(now_mono_ns)?;
        }
        Ok(())
    }

    /// Moves the live file to `.1` (shifting the older ones, dropping the oldest beyond
    /// [`RotationSettings::keep`]) and starts a new live file with the header.
    fn rotate(&mut self, now_mono_ns: i64) -> io::Result<()> {
        shift(&self.path, self.settings.keep).map_err(|e| self.named(e))?;
        let (file, file_bytes) = open_live(&self.path, &self.header).map_err(|e| self.named(e))?;
        self.file = file;
        self.file_bytes = file_bytes;
        self.data_bytes = 0;
        self.opened_mono_ns = now_mono_ns;
        self.rotations += 1;
        Ok(())
    }

    /// Counts `n` bytes written (when `written` is `Ok`), naming the file in an error.
    fn note_written(&mut self, n: usize, written: io::Result<()>) -> io::Result<()> {
        written.map_err(|e| self.named(e))?;
        self.file_bytes += n as u64;
        self.data_bytes += n as u64;
        Ok(())
    }

    fn named(&self, e: io::Error) -> io::Error {
        io::Error::new(e.kind(), format!("{}: {e}", self.path.display()))
    }

    /// The buffer is full: writes it out up to its last complete line (keeping a partial line
    /// for the flush that completes it).
    fn spill(&mut self) -> io::Result<()> {
        let Some(last_nl) = self.buf.iter().rposition(|&b| b == b'\n') else {
            return Ok(());
        };
        let n = last_nl + 1;
        let written = self.file.write_all(&self.buf[..n]);
        self.note_written(n, written)?;
        self.buf.copy_within(n.., 0);
        self.buf.truncate(self.buf.len() - n);
        Ok(())
    }
}

impl Write for RotatingFile {
    /// Buffers `data` (never allocates). When it does not fit, the buffered whole lines are
    /// written out first; a partial line plus `data` larger than the buffer goes straight to the
    /// file.
    fn write(&mut self, data: &[u8]) -> io::Result<usize> {
        let cap = self.buf.capacity();
        if self.buf.len() + data.len() > cap {
            self.spill()?;
        }
        if self.buf.len() + data.len() > cap {
            let pending = self.file.write_all(&self.buf);
            self.note_written(self.buf.len(), pending)?;
            self.buf.clear();
            let direct = self.file.write_all(data);
            self.note_written(data.len(), direct)?;
        } else {
            self.buf.extend_from_slice(data);
        }
        Ok(data.len())
    }

    fn write_all(&mut self, data: &[u8]) -> io::Result<()> {
        self.write(data).map(|_| ())
    }

    /// Writes the buffer out and rotates if due ([`RotatingFile::flush_at`] now).
    fn flush(&mut self) -> io::Result<()> {
        self.flush_at(monotonic_ns())
    }
}

/// `<path>.<n>`.
fn numbered(path: &Path, n: usize) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(format!(".{n}"));
    PathBuf::from(s)
}

/// Renames `path.(keep-1)` → `path.keep`, …, `path.1` → `path.2`, `path` → `path.1` (the old
/// `path.keep` is replaced, so at most `keep` rotated files remain; missing ones are skipped).
fn shift(path: &Path, keep: usize) -> io::Result<()> {
    for n in (1..keep).rev() {
        match std::fs::rename(numbered(path, n), numbered(path, n + 1)) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    std::fs::rename(path, numbered(path, 1))
}

/// Creates (truncating) the live file and writes the header; returns it and its length.
fn open_live(path: &Path, header: &[u8]) -> io::Result<(File, u64)> {
    let mut file = OpenOptions::new()
        .create(true)
        .write(true)
        .truncate(true)
        .open(path)?;
    file.write_all(header)?;
    Ok((file, header.len() as u64))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "step,stamp_ns,id,x_m";

    fn temp_dir(test: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("roadfuse-track-log-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        dir
    }

    /// Small files for the tests: rotation at 64 KiB, 4 KiB buffer, keep 3.
    fn small() -> RotationSettings {
        RotationSettings {
            max_bytes: MIN_MAX_BYTES,
            keep: 3,
            buffer_bytes: MIN_BUFFER_BYTES,
            ..RotationSettings::default()
        }
    }

    /// Line `i`: distinct, of varying length (27 ..= 90 bytes with the newline).
    fn line(i: usize) -> String {
        format!(
            "{i},{},{},{}\n",
            i * 100_000_000,
            i % 64,
            "x".repeat(i * 7 % 64)
        )
    }

    fn read(p: &Path) -> String {
        std::fs::read_to_string(p).expect("read")
    }

    #[test]
    fn lines_across_rotations_keep_whole_lines_and_the_newest_tail() {
        let dir = temp_dir("rotate");
        let path = dir.join("tracks_live.csv");
        let mut f = RotatingFile::create(&path, HEADER, small()).expect("create");
        let buf_ptr = f.buf.as_ptr();
        let mut written = Vec::new();
        let mut i = 0;
        // Flush after every 20 lines (a step's worth) until the 4th rotation's file has begun.
        while f.rotations() < 4 {
            for _ in 0..20 {
                let l = line(i);
                f.write_all(l.as_bytes()).expect("write");
                written.push(l);
                i += 1;
            }
            f.flush().expect("flush");
        }
        for _ in 0..5 {
            let l = line(i);
            f.write_all(l.as_bytes()).expect("write");
            written.push(l);
            i += 1;
        }
        f.flush().expect("flush");
        // The buffer was never reallocated: writes did not allocate.
        assert_eq!(f.buf.as_ptr(), buf_ptr);
        assert_eq!(f.buf.capacity(), MIN_BUFFER_BYTES);

        // Kept: the live file and `keep` = 3 rotated files; the 4th oldest was dropped.
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .expect("ls")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "tracks_live.csv",
                "tracks_live.csv.1",
                "tracks_live.csv.2",
                "tracks_live.csv.3"
            ]
        );
        let mut kept = String::new();
        for p in [3, 2, 1].map(|n| f.rotated_path(n)).iter().chain([&path]) {
            let text = read(p);
            let body = text
                .strip_prefix(&format!("{HEADER}\n"))
                .unwrap_or_else(|| panic!("{} does not start with the header", p.display()));
            assert!(body.ends_with('\n'), "{} ends in a torn line", p.display());
            assert!(!body.contains(HEADER), "one header per file");
            if p != &path {
                // Rotated at the first flush past the limit: over it by less than one flush.
                let len = text.len() as u64;
                assert!(
                    len > MIN_MAX_BYTES && len < MIN_MAX_BYTES + 20 * 90,
                    "{len}"
                );
            }
            kept.push_str(body);
        }
        // What is kept is exactly the tail of what was written, whole lines in order.
        let all: String = written.concat();
        assert!(
            all.ends_with(&kept),
            "kept files are not the tail of the log"
        );
        assert!(kept.len() > 3 * MIN_MAX_BYTES as usize);
        assert!(kept.starts_with(&line(written.len() - kept.lines().count())));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn nothing_reaches_the_file_before_the_flush_and_no_partial_line_ever() {
        let dir = temp_dir("partial");
        let path = dir.join("tracks_p.csv");
        let mut f = RotatingFile::create(&path, HEADER, small()).expect("create");
        let header = format!("{HEADER}\n");
        assert_eq!(read(&path), header, "the header is there from the start");
        f.write_all(b"1,100,7,").expect("write");
        assert_eq!(read(&path), header, "buffered until the flush");
        f.write_all(b"12.5\n2,200,").expect("write");
        assert_eq!(read(&path), header);
        // A flush mid-line (the node never does this) writes what is buffered.
        f.write_all(b"8,3.25\n").expect("write");
        f.flush().expect("flush");
        assert_eq!(read(&path), format!("{header}1,100,7,12.5\n2,200,8,3.25\n"));

        // Filling the buffer without a flush: only whole lines reach the file, the partial one
        // waits for the flush that completes it.
        let mut expected = read(&path);
        let mut flushed_lines = expected.clone();
        f.write_all(b"3,300,").expect("write");
        let mut n = 0;
        while f.buffered() + 90 < MIN_BUFFER_BYTES {
            let l = line(1000 + n);
            f.write_all(l.as_bytes()).expect("write");
            n += 1;
        }
        assert_eq!(read(&path), flushed_lines, "nothing spilled yet");
        let before_spill = f.buffered();
        f.write_all(b"9,9.5\n4,400,").expect("write");
        f.write_all(&[b'y'; 200]).expect("write");
        let text = read(&path);
        assert!(text.len() > flushed_lines.len(), "the full buffer spilled");
        assert!(text.ends_with('\n'), "a spill writes whole lines only");
        assert!(!text.ends_with("4,400,\n"));
        assert!(f.buffered() < before_spill);
        f.write_all(b",z\n").expect("write");
        f.flush().expect("flush");
        expected.push_str("3,300,");
        for k in 0..n {
            expected.push_str(&line(1000 + k));
        }
        expected.push_str("9,9.5\n4,400,");
        expected.push_str(&"y".repeat(200));
        expected.push_str(",z\n");
        assert_eq!(read(&path), expected);
        flushed_lines = expected;

        // A write larger than the buffer goes straight through (after what is buffered).
        let big = "b".repeat(2 * MIN_BUFFER_BYTES) + "\n";
        f.write_all(b"5,").expect("write");
        f.write_all(big.as_bytes()).expect("write");
        assert_eq!(read(&path), format!("{flushed_lines}5,{big}"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn rotation_by_age() {
        let dir = temp_dir("age");
        let path = dir.join("tracks_a.csv");
        let settings = RotationSettings {
            max_bytes: 0,
            max_age_s: 10.0,
            keep: 1,
            ..small()
        };
        let mut f = RotatingFile::create(&path, HEADER, settings).expect("create");
        let t0 = f.opened_mono_ns;
        f.write_all(b"1\n").expect("write");
        f.flush_at(t0 + 9_000_000_000).expect("flush");
        assert_eq!(f.rotations(), 0, "younger than 10 s");
        f.write_all(b"2\n").expect("write");
        f.flush_at(t0 + 10_000_000_000).expect("flush");
        assert_eq!(f.rotations(), 1);
        assert_eq!(read(&f.rotated_path(1)), format!("{HEADER}\n1\n2\n"));
        assert_eq!(read(&path), format!("{HEADER}\n"));
        // A file with no line is never rotated (no empty files piling up).
        f.flush_at(t0 + 100_000_000_000).expect("flush");
        assert_eq!(f.rotations(), 1);
        f.write_all(b"3\n").expect("write");
        f.flush_at(t0 + 21_000_000_000).expect("flush");
        assert_eq!(f.rotations(), 2);
        // keep = 1: only the newest rotated file remains.
        assert_eq!(read(&f.rotated_path(1)), format!("{HEADER}\n3\n"));
        assert!(!f.rotated_path(2).exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_existing_log_is_rotated_away_not_overwritten() {
        let dir = temp_dir("existing");
        let path = dir.join("tracks_r.csv");
        std::fs::write(&path, "old header\nold line\n").expect("write");
        let mut f = RotatingFile::create(&path, HEADER, small()).expect("create");
        assert_eq!(read(&f.rotated_path(1)), "old header\nold line\n");
        f.write_all(b"new\n").expect("write");
        f.flush().expect("flush");
        assert_eq!(read(&path), format!("{HEADER}\nnew\n"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn settings_list_every_problem_and_deny_unknown_keys() {
        let bad = RotationSettings {
            max_bytes: 1000,
            max_age_s: f64::NAN,
            keep: 0,
            buffer_bytes: 16,
            sync_on_flush: false,
        };
        let problems = bad.problems("f.toml: [track_log] ");
        assert_eq!(problems.len(), 4, "{problems:?}");
        for field in ["max_bytes", "max_age_s", "keep", "buffer_bytes"] {
            assert!(
                problems
                    .iter()
                    .any(|p| p.starts_with(&format!("f.toml: [track_log] {field} ="))),
                "{field}: {problems:?}"
            );
        }
        let dir = temp_dir("bad-settings");
        let err = RotatingFile::create(&dir.join("t.csv"), HEADER, bad).expect_err("accepted");
        assert!(
            matches!(err, TrackLogError::Settings(ref p) if p.len() == 4),
            "{err}"
        );
        assert!(!dir.join("t.csv").exists(), "nothing created");
        assert!(RotationSettings::default().problems("").is_empty());
        let zero = RotationSettings {
            max_bytes: 0,
            max_age_s: 0.0,
            ..RotationSettings::default()
        };
        assert!(zero.problems("").is_empty(), "0 turns rotation off");
        let parsed: RotationSettings =
            serde_json::from_str(r#"{"max_bytes": 1048576, "keep": 2}"#).expect("parse");
        assert_eq!((parsed.max_bytes, parsed.keep), (1 << 20, 2));
        assert!(serde_json::from_str::<RotationSettings>(r#"{"keep": 2, "retain": 3}"#).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
