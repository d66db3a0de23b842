//! A doorbell: how a thread of a node (a device reader, a client) wakes the node's loop. The
//! thread rings its [`Bell`]; the loop registers the [`Door`] with its [`crate::Waiter`] (or
//! any mio poll), which becomes readable, and drains it before it looks for what came.
//! Rings while wake-ups are pending are merged, never blocking the ringing thread.

use std::{
    io::{Read, Write},
    os::unix::net::UnixStream,
};

/// The ringing thread's end.
#[derive(Debug)]
pub struct Bell(UnixStream);

/// The waiting loop's end.
#[derive(Debug)]
pub struct Door(mio::net::UnixStream);

/// A connected bell and door.
pub fn doorbell() -> std::io::Result<(Bell, Door)> {
    let (tx, rx) = UnixStream::pair()?;
    tx.set_nonblocking(true)?;
    rx.set_nonblocking(true)?;
    Ok((Bell(tx), Door(mio::net::UnixStream::from_std(rx))))
}

impl Bell {
    /// Wakes the door's waiter (a full socket means wake-ups are pending already).
    pub fn ring(&self) {
        let _ = (&self.0).write(&[1]);
    }
}

impl Door {
    /// The socket to register with a waiter or poll.
    pub fn source(&mut self) -> &mut mio::net::UnixStream {
        &mut self.0
    }

    /// Takes every pending ring (call before looking for what came).
    pub fn drain(&mut self) {
        let mut buf = [0u8; 256];
        while matches!(self.0.read(&mut buf), Ok(n) if n > 0) {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rings_make_the_door_readable_until_drained() {
        let (bell, mut door) = doorbell().expect("pair");
        let mut poll = mio::Poll::new().expect("poll");
        poll.registry()
            .register(door.source(), mio::Token(0), mio::Interest::READABLE)
            .expect("register");
        let mut events = mio::Events::with_capacity(4);
        let wait = |poll: &mut mio::Poll, events: &mut mio::Events| {
            poll.poll(events, Some(std::time::Duration::from_millis(50))).expect("poll");
            !events.is_empty()
        };
        assert!(!wait(&mut poll, &mut events), "quiet before a ring");
        // Many rings (more than the socket holds) never block and merge into one wake-up.
        for _ in 0..1_000_000 {
            bell.ring();
        }
        assert!(wait(&mut poll, &mut events), "a ring wakes");
        door.drain();
        bell.ring();
        assert!(wait(&mut poll, &mut events), "a ring after draining wakes again");
    }
}
