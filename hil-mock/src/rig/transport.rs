//! The byte streams between the rig loop and the host: an in-process `tokio::io::duplex`
//! pair per board, or a pty per board. Either way the rig loop sees one source of incoming
//! bytes (tagged with the board and the stream's generation, [`Links::recv`]) and one
//! endpoint per board to send to.
//!
//! In-process streams are polled directly by the rig loop (no tasks, no thread hops: a
//! lockstep round trip costs one wake-up each way); ptys are served by a reader and a writer
//! thread per board. When the host does not read (not connected, or too slow), outgoing
//! bytes that do not fit are dropped, as a UART's bytes are when nobody listens.
//!
//! In-process streams are polled outside tokio's cooperative budget ([`unbudgeted`]): the
//! rig loop polls every stream every tick, often without yielding in between (a host that
//! answers before the rig waits never makes it wait), and once a task's budget of 128 polls
//! is spent tokio answers every further poll with `Pending`. A refused write then looked like
//! a full stream and a board's telemetry was dropped: the lockstep host waited for that frame
//! while the rig waited for the host's commands, until every link timed out at once.

use std::future::Future;
use std::io::{self, Read, Write};
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll, Waker};
use std::time::Duration;

use serialport::{SerialPort, TTYPort};
use tokio::io::{AsyncRead, AsyncWrite, DuplexStream, ReadBuf};
use tokio::sync::mpsc;

use super::{PtyPort, RigPort};
use crate::world::Arm;
use robot::BoardInfo;

/// Buffer of each in-process duplex stream, bytes.
const DUPLEX_BUFFER: usize = 1 << 16;
/// Queued outgoing chunks per board before bytes are dropped.
const OUT_QUEUE: usize = 512;
/// Read chunk, bytes.
const READ_CHUNK: usize = 4096;

/// Which transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    InProcess,
    Pty,
}

/// Bytes the host sent to one board.
#[derive(Debug)]
pub(crate) struct Incoming {
    pub board: usize,
    pub generation: u32,
    pub bytes: Vec<u8>,
}

/// Everything the rig loop talks through.
pub(crate) struct Links {
    rx: mpsc::UnboundedReceiver<Incoming>,
    /// Keeps `rx` open when no pty thread holds a sender (in-process links).
    _keep_open: mpsc::UnboundedSender<Incoming>,
    pub ends: Vec<Endpoint>,
    next: usize,
}

impl Links {
    /// The next bytes from the host, if any (ready or registering `cx` for a wake-up).
    fn poll_recv(&mut self, cx: &mut Context<'_>) -> Poll<Option<Incoming>> {
        let n = self.ends.len();
        for k in 0..n {
            let i = (self.next + k) % n;
            if let Some(m) = self.ends[i].poll_read(cx) {
                self.next = i + 1;
                return Poll::Ready(Some(m));
            }
        }
        unbudgeted(cx, |cx| self.rx.poll_recv(cx))
    }

    /// The next bytes from the host if some are waiting now.
    pub fn try_recv(&mut self) -> Option<Incoming> {
        let mut cx = Context::from_waker(Waker::noop());
        match self.poll_recv(&mut cx) {
            Poll::Ready(m) => m,
            Poll::Pending => None,
        }
    }

    /// Waits for the next bytes from the host.
    pub async fn recv(&mut self) -> Option<Incoming> {
        std::future::poll_fn(|cx| self.poll_recv(cx)).await
    }
}

/// The rig side of one board's link.
pub(crate) struct Endpoint {
    board: usize,
    generation: u32,
    kind: EndKind,
    /// Outgoing bytes dropped because the host did not read.
    pub overflowed: u64,
}

enum EndKind {
    InProcess {
        stream: Option<DuplexStream>,
        buf: Vec<u8>,
        replug: mpsc::UnboundedSender<DuplexStream>,
    },
    Pty {
        writer: std::sync::mpsc::SyncSender<Vec<u8>>,
        stop: Arc<AtomicBool>,
        _slave: TTYPort,
    },
}

/// Opens one link per board (must run inside the rig's tokio runtime).
pub(crate) fn open(
    kind: Kind,
    boards: &[(Arm, BoardInfo)],
) -> io::Result<(Links, Vec<RigPort>, Vec<PtyPort>)> {
    let (tx, rx) = mpsc::unbounded_channel();
    let mut ends = Vec::new();
    let mut ports = Vec::new();
    let mut ptys = Vec::new();
    for (board, (arm, info)) in boards.iter().enumerate() {
        match kind {
            Kind::InProcess => {
                let (replug_tx, replugs) = mpsc::unbounded_channel();
                let mut end = Endpoint {
                    board,
                    generation: 0,
                    kind: EndKind::InProcess {
                        stream: None,
                        buf: vec![0; READ_CHUNK],
                        replug: replug_tx,
                    },
                    overflowed: 0,
                };
                let stream = end.plug();
                ports.push(RigPort {
                    arm: *arm,
                    board_id: info.id,
                    joints: info.joints.clone(),
                    stream,
                    replugs,
                });
                ends.push(end);
            }
            Kind::Pty => {
                let (end, path) = pty_endpoint(board, tx.clone())?;
                ptys.push(PtyPort {
                    arm: *arm,
                    board_id: info.id,
                    joints: info.joints.clone(),
                    path,
                });
                ends.push(end);
            }
        }
    }
    Ok((
        Links {
            rx,
            _keep_open: tx,
            ends,
            next: 0,
        },
        ports,
        ptys,
    ))
}

fn pty_endpoint(
    board: usize,
    incoming: mpsc::UnboundedSender<Incoming>,
) -> io::Result<(Endpoint, String)> {
    let (master, slave) = TTYPort::pair().map_err(io::Error::other)?;
    let path = slave
        .name()
        .ok_or_else(|| io::Error::other("pty without a slave name"))?;
    let mut reader = master.try_clone_native().map_err(io::Error::other)?;
    reader
        .set_timeout(Duration::from_millis(50))
        .map_err(io::Error::other)?;
    let mut writer_port = master;
    let stop = Arc::new(AtomicBool::new(false));
    let (writer, out_rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(OUT_QUEUE);
    std::thread::Builder::new()
        .name(format!("rig-pty-w{board}"))
        .spawn(move || {
            while let Ok(bytes) = out_rx.recv() {
                if writer_port.write_all(&bytes).is_err() {
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        })?;
    {
        let stop = stop.clone();
        let incoming = incoming.clone();
        std::thread::Builder::new()
            .name(format!("rig-pty-r{board}"))
            .spawn(move || {
                let mut buf = vec![0u8; READ_CHUNK];
                while !stop.load(Ordering::Relaxed) {
                    match reader.read(&mut buf) {
                        Ok(0) => std::thread::sleep(Duration::from_millis(5)),
                        Ok(n) => {
                            let msg = Incoming {
                                board,
                                generation: 0,
                                bytes: buf[..n].to_vec(),
                            };
                            if incoming.send(msg).is_err() {
                                break;
                            }
                        }
                        Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            })?;
    }
    Ok((
        Endpoint {
            board,
            generation: 0,
            kind: EndKind::Pty {
                writer,
                stop,
                _slave: slave,
            },
            overflowed: 0,
        },
        path,
    ))
}

/// Polls `f` once outside tokio's cooperative budget (see the module docs): `Pending` then
/// only ever means the stream has no data (read) or no room (write).
fn unbudgeted<T>(cx: &mut Context<'_>, f: impl FnMut(&mut Context<'_>) -> Poll<T>) -> Poll<T> {
    let fut = std::pin::pin!(tokio::task::coop::unconstrained(std::future::poll_fn(f)));
    fut.poll(cx)
}

impl Endpoint {
    /// The generation of the stream bytes are accepted from.
    pub fn generation(&self) -> u32 {
        self.generation
    }

    /// Bytes the host wrote to an in-process stream, if any.
    fn poll_read(&mut self, cx: &mut Context<'_>) -> Option<Incoming> {
        let EndKind::InProcess { stream, buf, .. } = &mut self.kind else {
            return None;
        };
        let s = stream.as_mut()?;
        let mut rb = ReadBuf::new(buf);
        match unbudgeted(cx, |cx| Pin::new(&mut *s).poll_read(cx, &mut rb)) {
            Poll::Ready(Ok(())) if !rb.filled().is_empty() => Some(Incoming {
                board: self.board,
                generation: self.generation,
                bytes: rb.filled().to_vec(),
            }),
            // The host dropped its end (or the stream failed): nothing more will come.
            Poll::Ready(_) => {
                *stream = None;
                None
            }
            Poll::Pending => None,
        }
    }

    /// Sends bytes to the host (dropped if the host does not keep up, or while unplugged).
    pub fn send(&mut self, bytes: Vec<u8>) {
        match &mut self.kind {
            EndKind::InProcess { stream, .. } => {
                let Some(s) = stream.as_mut() else {
                    return;
                };
                let mut cx = Context::from_waker(Waker::noop());
                let mut rest = &bytes[..];
                while !rest.is_empty() {
                    match unbudgeted(&mut cx, |cx| Pin::new(&mut *s).poll_write(cx, rest)) {
                        Poll::Ready(Ok(n)) if n > 0 => rest = &rest[n..],
                        Poll::Ready(Ok(_)) | Poll::Ready(Err(_)) => {
                            *stream = None;
                            return;
                        }
                        Poll::Pending => {
                            self.overflowed += rest.len() as u64;
                            return;
                        }
                    }
                }
            }
            EndKind::Pty { writer, .. } => {
                let len = bytes.len() as u64;
                if writer.try_send(bytes).is_err() {
                    self.overflowed += len;
                }
            }
        }
    }

    /// Pulls the cable: an in-process stream is closed (the host reads end of file) and a
    /// new generation begins, so bytes still in flight from the old stream are refused; a
    /// pty stays open but silent (the rig loop drops its bytes while the link is lost) and
    /// keeps its generation (its reader tags every byte with generation 0: the host's bytes
    /// after the outage are the same stream's).
    pub fn unplug(&mut self) {
        if let EndKind::InProcess { stream, .. } = &mut self.kind {
            self.generation = self.generation.wrapping_add(1);
            *stream = None;
        }
    }

    /// Plugs the cable in again: an in-process link gets a fresh stream, handed to the host
    /// through its port's `replugs`.
    pub fn replug(&mut self) {
        if matches!(self.kind, EndKind::InProcess { .. }) {
            let host = self.plug();
            if let EndKind::InProcess { replug, .. } = &self.kind {
                // The host may have gone; then nobody wants the stream.
                let _ = replug.send(host);
            }
        }
    }

    /// A fresh in-process stream pair; returns the host end.
    fn plug(&mut self) -> DuplexStream {
        let (host, rig) = tokio::io::duplex(DUPLEX_BUFFER);
        if let EndKind::InProcess { stream, .. } = &mut self.kind {
            *stream = Some(rig);
        }
        host
    }
}

impl Drop for Endpoint {
    fn drop(&mut self) {
        if let EndKind::Pty { stop, .. } = &mut self.kind {
            stop.store(true, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncReadExt;

    /// The rig loop sends every board's telemetry each tick without yielding to the runtime
    /// when the host answers before it waits. Tokio's cooperative budget (128 polls per task
    /// turn) must not make those writes look like a full stream: a dropped telemetry frame
    /// leaves a lockstep host waiting for it while the rig waits for the host's commands.
    #[test]
    fn sends_are_not_refused_by_the_task_budget() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .expect("runtime");
        let boards: Vec<(Arm, BoardInfo)> = vec![(
            Arm::Follower,
            BoardInfo {
                id: 1,
                port: Some("rig".into()),
                joints: vec![0],
            },
        )];
        let (mut links, mut ports, _) = {
            let _e = rt.enter();
            open(Kind::InProcess, &boards).expect("links")
        };
        let mut host = ports.remove(0).stream;
        let frames = 1000usize;
        rt.block_on(async {
            // One task turn, no await: as a rig loop that never has to wait.
            for k in 0..frames {
                links.ends[0].send(vec![(k % 251) as u8; 16]);
                // The rig also drains what the host sent, as every tick does.
                assert!(links.try_recv().is_none());
            }
        });
        assert_eq!(
            links.ends[0].overflowed, 0,
            "bytes dropped with room in the stream"
        );
        let mut got = vec![0u8; frames * 16];
        rt.block_on(host.read_exact(&mut got))
            .expect("every byte arrives");
        assert!(got
            .chunks(16)
            .enumerate()
            .all(|(k, c)| c.iter().all(|&b| b == (k % 251) as u8)));
    }
}
