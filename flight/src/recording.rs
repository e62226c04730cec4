//! Flight's session recording: `[recording]` and `--record DIR` turned
//! into a running [`Recorder`], and the [`FlightRecorder`]s the EGM thread
//! and the executor record through.
//!
//! The recorder's thread does the disk work; the 250 Hz loop only hands
//! messages over (see [`ptwl_record::writer`]). Log times are UNIX time:
//! flight time plus the wall-clock time of flight's clock epoch, so
//! flight's and ground's files of one session line up in a viewer.

use std::path::PathBuf;
use std::time::Duration;

use ptwl_control::config::LoadedFlightConfig;
use ptwl_record::writer::unix_now_ns;
use ptwl_record::{
    ConfigRec, FlightRecorder, RecordError, RecordReport, Recorder, RecorderSettings,
};

use crate::io::FlightClock;

/// Where a run records.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum RecordTo {
    /// As `[recording]` says (on by default, into its `dir`).
    #[default]
    Config,
    /// Into this folder, whatever `[recording]` says about `enabled`.
    Dir(PathBuf),
    /// Not at all.
    Off,
}

/// A running recording of flight.
#[derive(Debug)]
pub struct FlightRecording {
    recorder: Recorder,
    config: ConfigRec,
}

impl FlightRecording {
    /// Starts recording as `to` and `cfg`'s `[recording]` say, files named
    /// `prefix-…`; `None` when recording is off. `notes` (scene, seed)
    /// are written with flight's limits at the start of every file.
    pub fn start(
        cfg: &LoadedFlightConfig,
        to: &RecordTo,
        prefix: &str,
        clock: &FlightClock,
        notes: Vec<(String, String)>,
    ) -> Result<Option<FlightRecording>, RecordError> {
        let r = &cfg.flight.recording;
        let dir = match to {
            RecordTo::Off => return Ok(None),
            RecordTo::Config if !r.enabled => return Ok(None),
            RecordTo::Config => r.dir.clone(),
            RecordTo::Dir(d) => d.clone(),
        };
        let origin = unix_now_ns().saturating_sub(ptwl_record::writer::nanos(clock.now().secs()));
        let settings = RecorderSettings {
            dir,
            prefix: prefix.to_owned(),
            max_file_bytes: (r.max_file_mb * 1024.0 * 1024.0) as u64,
            max_file_s: r.max_file_s,
            flush_interval: Duration::from_secs_f64(r.flush_interval_s),
            capacity: r.queue,
            time_origin_ns: origin,
        };
        let mut config = ConfigRec::from_flight(cfg);
        config.notes = notes;
        let recorder = Recorder::start(settings, config.header())?;
        tracing::info!(file = %recorder.first_file().display(), "recording");
        Ok(Some(FlightRecording { recorder, config }))
    }

    /// A recorder for one producer (the EGM thread, the executor).
    pub fn recorder(&self) -> FlightRecorder {
        FlightRecorder::new(self.recorder.sink(), self.config.clone())
    }

    /// The first file.
    pub fn first_file(&self) -> PathBuf {
        self.recorder.first_file().to_owned()
    }

    /// Writes what waits and closes the file.
    pub fn finish(self) -> Result<RecordReport, RecordError> {
        self.recorder.finish()
    }
}
