//! The board protocol on a framed link: handshake, configure, arm, stop, ping.

use super::{FramedLink, LinkError};
use protocol::{
    ArmMode, BoardConfig, BoardSettings, CalibrationReport, CalibrationRequest, CalibrationStatus,
    ConfigureResult, Frame, Hello, HelloAck, HomingReport, HomingRequest, HomingStatus,
    SettingsReport, Telemetry, ToBoard, ToHost, PROTOCOL_VERSION, SCHEMA_HASH,
};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::time::timeout;

/// What a board said about itself in the handshake.
pub type BoardInfo = HelloAck;

/// How long the handshake waits for a HelloAck before it sends Hello again (up to the
/// reply timeout in all). A Hello or its answer can be lost: to line noise, or behind a full
/// buffer of stale bytes in a port just opened (on the emulated rig's ptys, a HelloAck that
/// found the queue to a host that had not read for seconds full was dropped, and a single
/// Hello then waited out the whole 5 s of `hpm status`).
pub const HELLO_RESEND: Duration = Duration::from_millis(250);

/// An open, handshaken session with one board.
pub struct BoardSession<T> {
    link: FramedLink<T>,
    info: BoardInfo,
    /// Hellos sent again that may still be answered (a late HelloAck is not a reset).
    late_acks: u32,
    /// How long to wait for an answer to a request.
    pub reply_timeout: Duration,
}

impl<T: AsyncRead + AsyncWrite + Unpin> BoardSession<T> {
    /// Opens a session: sends Hello (again every [`HELLO_RESEND`] while unanswered), waits
    /// up to `reply_timeout` for HelloAck and refuses a board with another protocol version,
    /// another schema hash or another id than `board_id`.
    pub async fn connect(io: T, board_id: u8, reply_timeout: Duration) -> Result<Self, LinkError> {
        let (link, ack, sent) = hello(io, board_id, reply_timeout).await?;
        if ack.protocol_version != PROTOCOL_VERSION {
            return Err(LinkError::VersionMismatch {
                board_version: ack.protocol_version,
                host_version: PROTOCOL_VERSION,
            });
        }
        if ack.schema_hash != SCHEMA_HASH {
            return Err(LinkError::SchemaMismatch {
                board: ack.board_id,
                board_hash: ack.schema_hash,
                host_hash: SCHEMA_HASH,
            });
        }
        if ack.board_id != board_id {
            return Err(LinkError::WrongBoard {
                expected: board_id,
                found: ack.board_id,
            });
        }
        Ok(Self {
            link,
            info: ack,
            late_acks: sent - 1,
            reply_timeout,
        })
    }

    /// Asks whatever board is on `io` who it is (Hello to [`protocol::BROADCAST_BOARD_ID`],
    /// sent again as in [`BoardSession::connect`]) and returns its answer as it came, whatever
    /// its id, protocol version or schema hash: for a port finder, which only reports.
    pub async fn probe(io: T, reply_timeout: Duration) -> Result<HelloAck, LinkError> {
        let (_, ack, _) = hello(io, protocol::BROADCAST_BOARD_ID, reply_timeout).await?;
        Ok(ack)
    }

    /// What the board reported in the handshake.
    pub fn info(&self) -> &BoardInfo {
        &self.info
    }

    /// Whether `ack`, received after the handshake, is a late answer to a Hello this session
    /// sent again (the same as the first answer, and no more of them than Hellos sent
    /// again): then it means nothing. Any other HelloAck answers somebody else's Hello.
    pub fn is_late_hello_ack(&mut self, ack: &HelloAck) -> bool {
        if self.late_acks > 0 && *ack == self.info {
            self.late_acks -= 1;
            true
        } else {
            false
        }
    }

    /// Sends a configuration and waits for the board to accept it.
    pub async fn configure(&mut self, config: &BoardConfig) -> Result<(), LinkError> {
        self.link.send(&ToBoard::Configure(config.clone())).await?;
        let board = self.info.board_id;
        let result = wait_for(
            &mut self.link,
            self.reply_timeout,
            "ConfigureResult",
            |m| match m {
                ToHost::ConfigureResult(r) => Some(*r),
                _ => None,
            },
        )
        .await?;
        match result {
            ConfigureResult::Accepted => Ok(()),
            ConfigureResult::Rejected(rejection) => {
                Err(LinkError::ConfigRejected { board, rejection })
            }
        }
    }

    /// Asks the board to energise in `mode` (its telemetry tells whether it did).
    pub async fn arm(&mut self, mode: ArmMode) -> Result<u32, LinkError> {
        self.link.send(&ToBoard::Arm(mode)).await
    }

    /// Power stage off; leaves Timeout and Fault.
    pub async fn stop(&mut self) -> Result<u32, LinkError> {
        self.link.send(&ToBoard::Stop).await
    }

    /// Round trip of a Ping, as the board's tick at the Pong and the wall time it took.
    pub async fn ping(&mut self, nonce: u32) -> Result<(u32, Duration), LinkError> {
        let start = std::time::Instant::now();
        self.link.send(&ToBoard::Ping(nonce)).await?;
        let tick = wait_for(&mut self.link, self.reply_timeout, "Pong", |m| match m {
            ToHost::Pong(p) if p.nonce == nonce => Some(p.tick),
            _ => None,
        })
        .await?;
        Ok((tick, start.elapsed()))
    }

    /// The board's next telemetry frame, waiting up to `limit` (`None` if none came): its
    /// mode and latched fault as found, when read before anything but Hello was sent.
    pub async fn next_telemetry(
        &mut self,
        limit: Duration,
    ) -> Result<Option<Telemetry>, LinkError> {
        match wait_for(&mut self.link, limit, "Telemetry", |m| match m {
            ToHost::Telemetry(t) => Some(t.clone()),
            _ => None,
        })
        .await
        {
            Ok(t) => Ok(Some(t)),
            Err(LinkError::Timeout { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// The board's stored settings (GetSettings).
    pub async fn get_settings(&mut self) -> Result<SettingsReport, LinkError> {
        self.link.send(&ToBoard::GetSettings).await?;
        self.settings_answer().await
    }

    /// Replaces the board's stored settings (SetSettings); the answer says whether they were
    /// written, rejected (which field) or the store failed.
    pub async fn set_settings(
        &mut self,
        settings: &BoardSettings,
    ) -> Result<SettingsReport, LinkError> {
        self.link
            .send(&ToBoard::SetSettings(settings.clone()))
            .await?;
        self.settings_answer().await
    }

    async fn settings_answer(&mut self) -> Result<SettingsReport, LinkError> {
        wait_for(
            &mut self.link,
            self.reply_timeout,
            "Settings",
            |m| match m {
                ToHost::Settings(r) => Some(r.clone()),
                _ => None,
            },
        )
        .await
    }

    /// Runs a calibration of every joint of the board with test current `current` A:
    /// sends Calibrate and returns every report until each joint has finished (Done or
    /// Failed) or the board ended it (a board-level Failed or Aborted), calling `progress`
    /// on each as it comes. When `cancel` completes first, sends AbortCalibration and waits
    /// for the Aborted report. At most `limit` in all.
    pub async fn calibrate(
        &mut self,
        current: f32,
        limit: Duration,
        cancel: impl std::future::Future<Output = ()>,
        mut progress: impl FnMut(&CalibrationReport),
    ) -> Result<Vec<CalibrationReport>, LinkError> {
        let board = self.info.board_id;
        let joints = usize::from(self.info.joint_count);
        self.link
            .send(&ToBoard::Calibrate(CalibrationRequest { current }))
            .await?;
        let mut reports = Vec::new();
        let mut finished = vec![false; joints];
        let mut aborting = false;
        let deadline = tokio::time::Instant::now() + limit;
        tokio::pin!(cancel);
        loop {
            let frame = tokio::select! {
                f = self.link.recv() => f?,
                () = &mut cancel, if !aborting => {
                    aborting = true;
                    self.link.send(&ToBoard::AbortCalibration).await?;
                    continue;
                }
                () = tokio::time::sleep_until(deadline) => {
                    // Leave the board safe before giving up.
                    self.link.send(&ToBoard::AbortCalibration).await?;
                    return Err(LinkError::Timeout { board, what: "calibration result", timeout: limit });
                }
            };
            let ToHost::Calibration(report) = frame.msg else {
                continue;
            };
            progress(&report);
            reports.push(report);
            let j = usize::from(report.joint);
            match report.status {
                CalibrationStatus::Running(_) => {}
                CalibrationStatus::Aborted => return Ok(reports),
                CalibrationStatus::Done(_) | CalibrationStatus::Failed(_) if j < joints => {
                    finished[j] = true;
                    if finished.iter().all(|&f| f) {
                        return Ok(reports);
                    }
                }
                // A board-level failure (refused start).
                CalibrationStatus::Done(_) | CalibrationStatus::Failed(_) => return Ok(reports),
            }
        }
    }

    /// Runs one homing search: sends Home and returns its reports up to the one that ended
    /// it (Done, Failed or Aborted), calling `progress` on each as it comes. When `cancel`
    /// completes first, sends Stop (which aborts it) and waits for the Aborted report; after
    /// `limit` in all, sends Stop and fails with a timeout.
    pub async fn home(
        &mut self,
        request: &HomingRequest,
        limit: Duration,
        cancel: impl std::future::Future<Output = ()>,
        mut progress: impl FnMut(&HomingReport),
    ) -> Result<Vec<HomingReport>, LinkError> {
        let board = self.info.board_id;
        self.link.send(&ToBoard::Home(*request)).await?;
        let mut reports = Vec::new();
        let mut stopping = false;
        let deadline = tokio::time::Instant::now() + limit;
        tokio::pin!(cancel);
        loop {
            let frame = tokio::select! {
                f = self.link.recv() => f?,
                () = &mut cancel, if !stopping => {
                    stopping = true;
                    self.link.send(&ToBoard::Stop).await?;
                    continue;
                }
                () = tokio::time::sleep_until(deadline) => {
                    self.link.send(&ToBoard::Stop).await?;
                    return Err(LinkError::Timeout { board, what: "homing result", timeout: limit });
                }
            };
            let ToHost::Homing(report) = frame.msg else {
                continue;
            };
            progress(&report);
            reports.push(report);
            if report.status != HomingStatus::Searching {
                return Ok(reports);
            }
        }
    }

    /// Closes the session and gives the transport back.
    pub fn into_inner(self) -> T {
        self.link.into_inner()
    }

    /// The framed link underneath, for streaming commands and reading telemetry.
    pub fn link(&mut self) -> &mut FramedLink<T> {
        &mut self.link
    }
}

/// Receives frames until `pick` accepts one or `limit` passes.
/// Says Hello to `board_id` on `io` (again every [`HELLO_RESEND`] while unanswered) and
/// waits up to `reply_timeout` for a HelloAck: the link, the answer and the Hellos sent.
async fn hello<T: AsyncRead + AsyncWrite + Unpin>(
    io: T,
    board_id: u8,
    reply_timeout: Duration,
) -> Result<(FramedLink<T>, HelloAck, u32), LinkError> {
    let mut link = FramedLink::new(io, board_id);
    // A leading delimiter flushes whatever half frame the board's decoder holds.
    link.send_raw(&[0]).await?;
    let hello = ToBoard::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        schema_hash: SCHEMA_HASH,
    });
    let deadline = tokio::time::Instant::now() + reply_timeout;
    let mut sent = 0u32;
    let ack = loop {
        link.send(&hello).await?;
        sent += 1;
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        let pick = |m: &ToHost| match m {
            ToHost::HelloAck(a) => Some(*a),
            _ => None,
        };
        match wait_for(&mut link, left.min(HELLO_RESEND), "HelloAck", pick).await {
            Ok(ack) => break ack,
            Err(LinkError::Timeout { board, what, .. }) if left <= HELLO_RESEND => {
                return Err(LinkError::Timeout {
                    board,
                    what,
                    timeout: reply_timeout,
                })
            }
            Err(LinkError::Timeout { .. }) => {}
            Err(e) => return Err(e),
        }
    };
    Ok((link, ack, sent))
}

async fn wait_for<T, R>(
    link: &mut FramedLink<T>,
    limit: Duration,
    what: &'static str,
    mut pick: impl FnMut(&ToHost) -> Option<R>,
) -> Result<R, LinkError>
where
    T: AsyncRead + AsyncWrite + Unpin,
{
    let board = link.board_id();
    let fut = async {
        loop {
            let Frame { msg, .. } = link.recv().await?;
            if let Some(r) = pick(&msg) {
                return Ok(r);
            }
        }
    };
    timeout(limit, fut).await.map_err(|_| LinkError::Timeout {
        board,
        what,
        timeout: limit,
    })?
}
