//! [`FakePartition`]: a TCP relay between a client and a server that a test
//! can cut and heal, to play a network partition (fault injection; a test
//! double, never shipped).
//!
//! Every accepted connection is relayed to the target by two copying
//! threads. [`FakePartition::cut`] shuts down every relayed connection in
//! both directions and makes new ones close at once (accepted, then
//! dropped: the client sees a reset or EOF, as across a partition with a
//! firewall that rejects); [`FakePartition::heal`] relays again. Plain
//! threads and blocking sockets: no async runtime needed.

use std::io;
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// A relay that can be cut (see the module docs).
#[derive(Debug)]
pub struct FakePartition {
    addr: SocketAddr,
    shared: Arc<Shared>,
}

#[derive(Debug, Default)]
struct Shared {
    cut: AtomicBool,
    /// Both ends of every relayed connection, to shut down on a cut.
    live: Mutex<Vec<TcpStream>>,
    stopped: AtomicBool,
}

impl Shared {
    fn shut_all(&self) {
        let mut live = self.live.lock().unwrap_or_else(|e| e.into_inner());
        for s in live.drain(..) {
            let _ = s.shutdown(Shutdown::Both);
        }
    }
}

impl FakePartition {
    /// A relay on a free loopback port towards `target`.
    pub fn start(target: SocketAddr) -> io::Result<Self> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let addr = listener.local_addr()?;
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        std::thread::Builder::new()
            .name("fake-partition".into())
            .spawn(move || {
                for conn in listener.incoming() {
                    if s.stopped.load(Ordering::Acquire) {
                        return;
                    }
                    let Ok(client) = conn else { continue };
                    if s.cut.load(Ordering::Acquire) {
                        drop(client);
                        continue;
                    }
                    let Ok(server) = TcpStream::connect(target) else {
                        continue;
                    };
                    let _ = relay(&s, client, server);
                }
            })?;
        Ok(Self { addr, shared })
    }

    /// Where clients connect.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Cuts every relayed connection and refuses new ones until
    /// [`heal`](Self::heal).
    pub fn cut(&self) {
        self.shared.cut.store(true, Ordering::Release);
        self.shared.shut_all();
    }

    /// Relays new connections again.
    pub fn heal(&self) {
        self.shared.cut.store(false, Ordering::Release);
    }
}

impl Drop for FakePartition {
    fn drop(&mut self) {
        self.shared.stopped.store(true, Ordering::Release);
        self.shared.shut_all();
        // Wake the accept loop so it sees `stopped`.
        let _ = TcpStream::connect(self.addr);
    }
}

/// Starts the two copying threads of one connection.
fn relay(s: &Arc<Shared>, client: TcpStream, server: TcpStream) -> io::Result<()> {
    let _ = client.set_nodelay(true);
    let _ = server.set_nodelay(true);
    {
        let mut live = s.live.lock().unwrap_or_else(|e| e.into_inner());
        // A cut that came after the accept but before this registration
        // must still end the connection (`cut` sets the flag, then takes
        // this lock).
        if s.cut.load(Ordering::Acquire) {
            let _ = client.shutdown(Shutdown::Both);
            let _ = server.shutdown(Shutdown::Both);
            return Ok(());
        }
        live.push(client.try_clone()?);
        live.push(server.try_clone()?);
    }
    let (c2, s2) = (client.try_clone()?, server.try_clone()?);
    std::thread::Builder::new()
        .name("fake-partition-up".into())
        .spawn(move || copy(client, server))?;
    std::thread::Builder::new()
        .name("fake-partition-down".into())
        .spawn(move || copy(s2, c2))?;
    Ok(())
}

fn copy(mut from: TcpStream, mut to: TcpStream) {
    let _ = io::copy(&mut from, &mut to);
    let _ = to.shutdown(Shutdown::Write);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    #[test]
    fn relays_until_cut_and_again_after_heal() {
        let echo = TcpListener::bind("127.0.0.1:0").unwrap();
        let target = echo.local_addr().unwrap();
        std::thread::spawn(move || {
            for c in echo.incoming().flatten() {
                std::thread::spawn(move || {
                    let mut c = c;
                    let mut r = c.try_clone().unwrap();
                    let _ = io::copy(&mut r, &mut c);
                });
            }
        });
        let p = FakePartition::start(target).unwrap();
        let mut c = TcpStream::connect(p.addr()).unwrap();
        c.write_all(b"ping").unwrap();
        let mut buf = [0u8; 4];
        c.read_exact(&mut buf).unwrap();
        assert_eq!(&buf, b"ping");
        p.cut();
        let mut rest = Vec::new();
        let n = c.read_to_end(&mut rest).unwrap_or(0);
        assert_eq!(n, 0, "a cut connection carries nothing more");
        let mut d = TcpStream::connect(p.addr()).unwrap();
        let _ = d.write_all(b"x");
        assert_eq!(d.read(&mut buf).unwrap_or(0), 0, "new ones close while cut");
        p.heal();
        let mut e = TcpStream::connect(p.addr()).unwrap();
        e.write_all(b"pong").unwrap();
        e.read_exact(&mut buf).unwrap();
        assert_eq!(&buf, b"pong");
    }
}
