//! The run log: plain timestamped lines in RUN_DIR/run.log, echoed to stderr when no
//! progress bar owns the terminal, and beside it RUN_DIR/events.jsonl, one JSON record per
//! line for scripts (the run defines the records).

use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// A run log.
pub struct Log {
    file: std::fs::File,
    events: std::fs::File,
    start: Instant,
    echo: bool,
}

fn open(path: &Path, append: bool) -> anyhow::Result<std::fs::File> {
    let mut o = std::fs::OpenOptions::new();
    if append {
        o.create(true).append(true);
    } else {
        o.create(true).write(true).truncate(true);
    }
    o.open(path).map_err(|e| {
        let what = if append { "open" } else { "create" };
        anyhow::anyhow!("{}: cannot {what}: {e}", path.display())
    })
}

impl Log {
    /// Create RUN_DIR/run.log and RUN_DIR/events.jsonl.
    pub fn create(dir: &Path, echo: bool) -> anyhow::Result<Log> {
        Log::open(dir, echo, false)
    }

    /// Open both for appending (a resumed run goes on in the same log).
    pub fn append(dir: &Path, echo: bool) -> anyhow::Result<Log> {
        Log::open(dir, echo, true)
    }

    fn open(dir: &Path, echo: bool, append: bool) -> anyhow::Result<Log> {
        Ok(Log {
            file: open(&dir.join("run.log"), append)?,
            events: open(&dir.join("events.jsonl"), append)?,
            start: Instant::now(),
            echo,
        })
    }

    /// Seconds since this log was opened (the session's clock).
    pub fn elapsed(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Append one record to events.jsonl, as one line of JSON.
    pub fn record(&mut self, rec: &impl serde::Serialize) {
        if let Ok(line) = serde_json::to_string(rec) {
            let _ = writeln!(self.events, "{line}");
        }
    }

    /// A second writer of this log for another part of the process (the coupling, while
    /// the run waits for its workers): the same file and clock.
    pub fn sink(&self) -> std::io::Result<LogSink> {
        Ok(LogSink {
            file: self.file.try_clone()?,
            start: self.start,
            echo: self.echo,
        })
    }

    /// Write a line.
    pub fn line(&mut self, msg: &str) {
        let line = format!("[{:9.2}s] {msg}", self.start.elapsed().as_secs_f64());
        let _ = writeln!(self.file, "{line}");
        if self.echo {
            eprintln!("{line}");
        }
    }
}

/// A second writer of a [`Log`] (see [`Log::sink`]): lines with the same clock into the
/// same file (the duplicated descriptor shares its offset, so lines never overwrite).
#[derive(Debug)]
pub struct LogSink {
    file: std::fs::File,
    start: Instant,
    echo: bool,
}

impl LogSink {
    /// Write a line.
    pub fn line(&self, msg: &str) {
        let line = format!("[{:9.2}s] {msg}", self.start.elapsed().as_secs_f64());
        let _ = writeln!(&self.file, "{line}");
        if self.echo {
            eprintln!("{line}");
        }
    }
}
