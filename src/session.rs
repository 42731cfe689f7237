//! One processing session: bytes as received → capture writer, parser, analyzer (with
//! the vision + pose stage) and logs, in stream order. The live link, the simulated
//! sweep and every headless command go through this one path, so a capture replayed
//! later gives exactly the rows written live.

use std::path::Path;

use crate::analysis::{Analyzer, Event, FrameRecord};
use crate::capture::{CaptureWriter, Compression};
use crate::profile::Profile;
use crate::protocol::{Annotation, FrameView, ParseStats, RawPacket, StreamParser};
use crate::report::Logs;

/// Why a session failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The capture could not be written.
    #[error(transparent)]
    Capture(#[from] crate::capture::Error),
    /// A log could not be written.
    #[error(transparent)]
    Report(#[from] crate::report::Error),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// See the module documentation.
#[derive(Debug)]
pub struct Session {
    parser: StreamParser,
    analyzer: Analyzer,
    writer: Option<CaptureWriter>,
    logs: Option<Logs>,
    pending_annotations: Vec<Annotation>,
}

impl Session {
    /// A session for `profile`, recording to `record` and logging into `log_dir` if given;
    /// with `append` both are continued rather than started anew.
    pub fn new(
        profile: Profile,
        record: Option<(&Path, Compression)>,
        log_dir: Option<&Path>,
        append: bool,
    ) -> Result<Self> {
        let writer = match record {
            Some((path, compression)) => Some(CaptureWriter::create(path, compression, append)?),
            None => None,
        };
        let logs = match log_dir {
            Some(dir) => Some(Logs::create(dir, append, profile.trajectory)?),
            None => None,
        };
        Ok(Self {
            parser: StreamParser::new(),
            analyzer: crate::pipeline::analyzer(profile),
            writer,
            logs,
            pending_annotations: Vec::new(),
        })
    }

    /// Sets the ground truth from the next packet on; the capture gets the ANNOTATION at
    /// the same point of the stream.
    pub fn annotate(&mut self, a: Annotation) {
        if let Some(w) = self.writer.as_mut() {
            w.annotate(&a);
        }
        self.pending_annotations.push(a);
    }

    /// Processes received bytes; `on_frame` sees every accepted frame's record and its
    /// view (the pixels, for the screen).
    pub fn bytes(
        &mut self,
        data: &[u8],
        host_time_us: Option<u64>,
        on_frame: impl FnMut(&FrameRecord, &FrameView<'_>),
    ) -> Result<()> {
        if let Some(w) = self.writer.as_mut() {
            w.received_at(data, host_time_us)?;
        }
        let parsed = self.parse(host_time_us, on_frame, |p, f| p.feed(data, f));
        self.analyzer.link.parse = *self.parser.stats();
        parsed
    }

    /// Runs the parser (`run` calls its `feed` or `finish`) with every packet it gives
    /// handled by [`on_packet`]; the first error, once the parser is done.
    fn parse(
        &mut self,
        host_time_us: Option<u64>,
        mut on_frame: impl FnMut(&FrameRecord, &FrameView<'_>),
        run: impl FnOnce(&mut StreamParser, &mut dyn FnMut(RawPacket<'_>)),
    ) -> Result<()> {
        let mut error = None;
        let Self {
            parser,
            analyzer,
            logs,
            pending_annotations,
            ..
        } = self;
        run(parser, &mut |raw| {
            if let Err(e) = on_packet(
                analyzer,
                logs.as_mut(),
                pending_annotations,
                &raw,
                host_time_us,
                &mut on_frame,
            ) {
                error.get_or_insert(e);
            }
        });
        error.map_or(Ok(()), Err)
    }

    /// Processes one packet already parsed elsewhere (a capture being replayed: the
    /// reader's parser has the counters). Nothing is recorded.
    pub fn packet(
        &mut self,
        raw: &RawPacket<'_>,
        on_frame: impl FnMut(&FrameRecord, &FrameView<'_>),
    ) -> Result<()> {
        on_packet(
            &mut self.analyzer,
            self.logs.as_mut(),
            &mut self.pending_annotations,
            raw,
            None,
            on_frame,
        )
    }

    /// The analyzer, to adjust before the first packet.
    pub fn analyzer_mut(&mut self) -> &mut Analyzer {
        &mut self.analyzer
    }

    /// The analyzer's state (link statistics, summary, receiver identity).
    #[must_use]
    pub fn analyzer(&self) -> &Analyzer {
        &self.analyzer
    }

    /// The parser's counters.
    #[must_use]
    pub fn parse_stats(&self) -> &ParseStats {
        self.parser.stats()
    }

    /// Bytes written to the capture so far.
    #[must_use]
    pub fn recorded_bytes(&self) -> u64 {
        self.writer.as_ref().map_or(0, CaptureWriter::written)
    }

    /// Ends the session: the stream's end for the parser, the last setting's row, the
    /// summary, and the capture closed. Returns the analyzer and the capture's size.
    pub fn finish(mut self) -> Result<(Analyzer, u64)> {
        let mut recorded = 0;
        if let Some(w) = self.writer.take() {
            recorded = w.finish()?;
        }
        self.parse(None, |_, _| {}, |p, f| p.finish(f))?;
        self.analyzer.link.parse = *self.parser.stats();
        if let Some(logs) = self.logs.as_mut() {
            logs.settings(&self.analyzer.finish())?;
            logs.close_segment()?;
            logs.summary(&self.analyzer.summary)?;
        }
        Ok((self.analyzer, recorded))
    }
}

/// The one place a packet is handled: pending annotations first (they were inserted
/// before it), then the analyzer, then the logs.
fn on_packet(
    analyzer: &mut Analyzer,
    mut logs: Option<&mut Logs>,
    pending_annotations: &mut Vec<Annotation>,
    raw: &RawPacket<'_>,
    host_time_us: Option<u64>,
    mut on_frame: impl FnMut(&FrameRecord, &FrameView<'_>),
) -> Result<()> {
    for a in pending_annotations.drain(..) {
        let mut bytes = Vec::new();
        if a.encode(&mut bytes).is_ok() {
            crate::protocol::parser::parse_all(&bytes, |p| {
                analyzer.packet(&p, None);
            });
        }
    }
    let event = analyzer.packet(raw, host_time_us);
    let finished = analyzer.drain_finished_settings();
    if let Some(logs) = logs.as_deref_mut() {
        logs.settings(&finished)?;
    }
    if let Event::Frame(record) = event {
        if let Some(logs) = logs {
            logs.frame(&record)?;
        }
        if let Ok(view) = FrameView::parse(raw.payload) {
            on_frame(&record, &view);
        }
    }
    Ok(())
}
