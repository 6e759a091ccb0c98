//! A worker's stdout and stderr, written to its run directory with a cap.
//!
//! A worker that prints in a loop would otherwise fill the store's disk
//! (and a full disk stops the whole sweep). Each stream keeps its first
//! half of the limit as it comes, then only the last half (in memory), and
//! when the stream ends writes a marker line saying how much was cut,
//! followed by that tail: the start (configuration, the first error) and
//! the end (the traceback) survive, the middle does not. While a run is
//! still printing past the first half, the file shows only that half.

use std::collections::VecDeque;
use std::io::Write;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// Bytes of a stream kept: the first `limit / 2` and the last `limit / 2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogLimit(pub u64);

impl Default for LogLimit {
    /// 20 MiB: a long run's progress lines fit whole, a runaway loop not.
    fn default() -> LogLimit {
        LogLimit(20 << 20)
    }
}

/// How long a stream may stay open after its worker's group was killed: a
/// descendant that left the group can hold the pipe, and must not hold up
/// the attempt's end.
const DRAIN: Duration = Duration::from_secs(2);

/// One stream being copied; [`Copier::finish`] ends it.
pub struct Copier {
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<std::io::Result<u64>>,
}

impl Copier {
    pub fn start(
        source: impl AsyncRead + Unpin + Send + 'static,
        file: std::fs::File,
        limit: LogLimit,
    ) -> Copier {
        let (stop, stopped) = oneshot::channel();
        let task = tokio::spawn(copy(source, file, limit, stopped));
        Copier {
            stop: Some(stop),
            task,
        }
    }

    /// Waits for the stream's end (at most [`DRAIN`] more), writes the
    /// kept tail and returns the bytes the stream carried.
    pub async fn finish(mut self) -> std::io::Result<u64> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        match (&mut self.task).await {
            Ok(result) => result,
            Err(e) => Err(std::io::Error::other(e)),
        }
    }
}

async fn copy(
    mut source: impl AsyncRead + Unpin,
    mut file: std::fs::File,
    limit: LogLimit,
    mut stopped: oneshot::Receiver<()>,
) -> std::io::Result<u64> {
    let head = (limit.0 / 2) as usize;
    let tail_cap = (limit.0 - limit.0 / 2) as usize;
    let mut written = 0usize;
    let mut tail: VecDeque<u8> = VecDeque::new();
    let mut cut = 0u64;
    let mut total = 0u64;
    let mut buf = vec![0u8; 64 << 10];
    let mut deadline: Option<tokio::time::Instant> = None;
    let mut failed = None;
    loop {
        let n = tokio::select! {
            read = source.read(&mut buf) => match read {
                Ok(n) => n,
                // The tail (the traceback) is still written below.
                Err(e) => {
                    failed = Some(e);
                    break;
                }
            },
            _ = &mut stopped, if deadline.is_none() => {
                deadline = Some(tokio::time::Instant::now() + DRAIN);
                continue;
            }
            _ = sleep_until(deadline), if deadline.is_some() => break,
        };
        if n == 0 {
            break;
        }
        total += n as u64;
        let mut chunk = &buf[..n];
        if written < head {
            let take = chunk.len().min(head - written);
            file.write_all(&chunk[..take])?;
            written += take;
            chunk = &chunk[take..];
        }
        tail.extend(chunk);
        if tail.len() > tail_cap {
            let over = tail.len() - tail_cap;
            tail.drain(..over);
            cut += over as u64;
        }
    }
    if cut > 0 {
        writeln!(
            file,
            "\n[sweep: {cut} bytes of this stream were cut here; the first {head} and the last {tail_cap} are kept (--log-limit)]"
        )?;
    }
    let (a, b) = tail.as_slices();
    file.write_all(a)?;
    file.write_all(b)?;
    file.flush()?;
    match failed {
        Some(e) => Err(e),
        None => Ok(total),
    }
}

async fn sleep_until(deadline: Option<tokio::time::Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d).await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn through(input: Vec<u8>, limit: u64) -> (Vec<u8>, u64) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.log");
        let file = std::fs::File::create(&path).unwrap();
        let copier = Copier::start(std::io::Cursor::new(input), file, LogLimit(limit));
        let total = copier.finish().await.unwrap();
        (std::fs::read(&path).unwrap(), total)
    }

    #[tokio::test]
    async fn a_short_stream_is_kept_whole() {
        let input: Vec<u8> = (0..100u8).collect();
        assert_eq!(through(input.clone(), 100).await, (input, 100));
    }

    #[tokio::test]
    async fn a_long_stream_keeps_its_head_and_tail_around_a_marker() {
        // 0..=9 repeated: 1000 bytes, limit 100 → first 50, last 50.
        let input: Vec<u8> = (0..1000).map(|i| b'0' + (i % 10) as u8).collect();
        let (out, total) = through(input.clone(), 100).await;
        assert_eq!(total, 1000);
        assert_eq!(&out[..50], &input[..50]);
        assert_eq!(&out[out.len() - 50..], &input[950..]);
        let middle = String::from_utf8(out[50..out.len() - 50].to_vec()).unwrap();
        assert_eq!(
            middle,
            "\n[sweep: 900 bytes of this stream were cut here; the first 50 and the last 50 are kept (--log-limit)]\n"
        );
    }
}
