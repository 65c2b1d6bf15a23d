//! The operator's terminal: lines typed on stdin as keys and answers, and holding both arms
//! until the operator answers.

use crate::coupling::Coupling;
use crate::pair::PairLinks;
use crate::record::OperatorKey;
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use std::io::{BufRead, IsTerminal};
use tokio::sync::mpsc;

/// Lines typed on stdin, read on a thread of their own (the terminal stays in line mode, so
/// Ctrl-C stays a signal); `None` once at the end of input.
pub struct Terminal {
    lines: mpsc::UnboundedReceiver<Option<String>>,
    /// The input has ended (nobody can answer any more).
    pub closed: bool,
    /// Whether a person is typing (stdin is a terminal): then the keys are shown.
    pub attended: bool,
}

impl Terminal {
    /// The operator's stdin: a thread reads its lines; `attended` if it is a terminal.
    pub fn start() -> Terminal {
        let (tx, lines) = mpsc::unbounded_channel();
        let attended = std::io::stdin().is_terminal();
        // A blocking read that outlives the session is harmless: the process exits past it.
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                if tx.send(Some(line)).is_err() {
                    return;
                }
            }
            let _ = tx.send(None);
        });
        Terminal {
            lines,
            closed: false,
            attended,
        }
    }

    /// Lines from `lines` instead of stdin (`None` ends the input), as if a person
    /// (`attended`) or a script typed them: what tests drive a session with.
    pub fn from_channel(
        lines: mpsc::UnboundedReceiver<Option<String>>,
        attended: bool,
    ) -> Terminal {
        Terminal {
            lines,
            closed: false,
            attended,
        }
    }

    /// A key typed since the last call, without waiting.
    pub fn key(&mut self) -> Option<OperatorKey> {
        while let Ok(line) = self.lines.try_recv() {
            match line {
                Some(l) => {
                    if let Some(k) = OperatorKey::parse(&l) {
                        return Some(k);
                    }
                }
                None => self.closed = true,
            }
        }
        None
    }

    /// Forgets what a person typed before now (keys meant for an earlier prompt); keys
    /// piped in by a script are all kept, in order.
    pub fn drain(&mut self) {
        if !self.attended {
            return;
        }
        while let Ok(line) = self.lines.try_recv() {
            if line.is_none() {
                self.closed = true;
            }
        }
    }

    /// The next line; `None` at the end of input or on Ctrl-C.
    pub async fn line(&mut self) -> Option<String> {
        if self.closed {
            return None;
        }
        tokio::select! {
            l = self.lines.recv() => match l {
                Some(Some(l)) => Some(l),
                _ => {
                    self.closed = true;
                    None
                }
            },
            _ = tokio::signal::ctrl_c() => None,
        }
    }
}

/// Holds both arms until the operator answers `prompt` with Enter; false if they typed `q`
/// or pressed Ctrl-C. With the input closed (nobody to answer) it neither holds nor waits.
pub async fn hold_for_enter(
    links: &mut PairLinks,
    coupling: &mut Coupling,
    term: &mut Terminal,
    prompt: &str,
    bar: &ProgressBar,
) -> Result<bool> {
    term.drain();
    if term.closed {
        return Ok(true);
    }
    bar.suspend(|| println!("{prompt}"));
    let (answer, hold) = crate::bilateral::hold_until(links, coupling, term.line(), |_| false)
        .await
        .context("holding both arms")?;
    let answer = answer.flatten();
    tracing::info!(
        cycles = hold.cycles,
        "held; largest joint drift {:.4} rad (leader), {:.4} rad (follower)",
        hold.leader_drift,
        hold.follower_drift
    );
    Ok(match answer {
        Some(l) => OperatorKey::parse(&l) != Some(OperatorKey::Quit),
        // End of input: go on without asking; Ctrl-C: stop.
        None => term.closed,
    })
}

/// The end of a command that moved the arms, at the bench: with a person at the terminal,
/// both arms hold until Enter (or Ctrl-C); without one, nothing (the caller stops them).
pub async fn hold_until_released(links: &mut PairLinks, coupling: &mut Coupling) {
    hold_until_released_on(links, coupling, &mut Terminal::start()).await
}

/// [`hold_until_released`] with the operator at `term`.
pub async fn hold_until_released_on(
    links: &mut PairLinks,
    coupling: &mut Coupling,
    term: &mut Terminal,
) {
    if term.attended {
        let prompt = "both arms holding; press Enter (or Ctrl-C) to power them off";
        let bar = ProgressBar::hidden();
        if let Err(e) = hold_for_enter(links, coupling, term, prompt, &bar).await {
            tracing::warn!("{e:#}");
        }
    }
}
