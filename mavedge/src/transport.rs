//! Datagram transports: UDP now, an in-memory pair for tests; a serial port can implement
//! the same trait later (framing it into datagrams at MAVLink frame boundaries).

use crate::endpoint::Endpoint;
use std::future::Future;
use std::io;
use std::net::SocketAddr;
use tokio::sync::{Mutex, mpsc};

/// Receives whole datagrams with their source and sends without blocking (a full socket
/// drops the datagram, as UDP does).
pub trait Transport: Send + Sync {
    /// Waits for one datagram; returns its length (truncated to `buf.len()`) and source.
    fn recv_from(
        &self,
        buf: &mut [u8],
    ) -> impl Future<Output = io::Result<(usize, SocketAddr)>> + Send;

    /// Sends one datagram now, or fails (e.g. `WouldBlock` when the socket is full).
    fn send_to(&self, buf: &[u8], to: SocketAddr) -> io::Result<usize>;

    fn local_addr(&self) -> io::Result<SocketAddr>;
}

/// A UDP socket bound for an endpoint (udpin: its address; udpout: an ephemeral port).
///
/// Sends go through a non-blocking std handle of the same socket: tokio's `try_send_to`
/// reports `WouldBlock` until the reactor has seen the socket writable once, which would
/// drop the first datagrams of a fresh socket.
#[derive(Debug)]
pub struct UdpTransport {
    socket: tokio::net::UdpSocket,
    sender: std::net::UdpSocket,
}

impl UdpTransport {
    /// Binds; needs a tokio runtime (the receive half registers with its reactor).
    pub async fn bind(endpoint: &Endpoint) -> io::Result<Self> {
        let bind = endpoint.bind_addr();
        let named = |e: io::Error| {
            io::Error::new(
                e.kind(),
                format!("endpoint {endpoint}: cannot bind {bind}: {e}"),
            )
        };
        let std_socket = std::net::UdpSocket::bind(bind).map_err(named)?;
        std_socket.set_nonblocking(true)?;
        let sender = std_socket.try_clone()?;
        let socket = tokio::net::UdpSocket::from_std(std_socket)?;
        Ok(UdpTransport { socket, sender })
    }

    pub fn socket(&self) -> &tokio::net::UdpSocket {
        &self.socket
    }
}

impl Transport for UdpTransport {
    async fn recv_from(&self, buf: &mut [u8]) -> io::Result<(usize, SocketAddr)> {
        self.socket.recv_from(buf).await
    }

    fn send_to(&self, buf: &[u8], to: SocketAddr) -> io::Result<usize> {
        self.sender.send_to(buf, to)
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }
}

/// One end of an in-memory datagram link. Datagrams sent to any address arrive at the
/// other end stamped with this end's address; [`MemoryTransport::injector`] lets a test
/// send as any address (a foreign sender).
#[derive(Debug)]
pub struct MemoryTransport {
    addr: SocketAddr,
    tx: mpsc::Sender<(Vec<u8>, SocketAddr)>,
    rx: Mutex<mpsc::Receiver<(Vec<u8>, SocketAddr)>>,
    inject: mpsc::Sender<(Vec<u8>, SocketAddr)>,
}

/// Sends datagrams into a [`MemoryTransport`] from any claimed source address.
#[derive(Debug, Clone)]
pub struct Injector {
    tx: mpsc::Sender<(Vec<u8>, SocketAddr)>,
}

impl Injector {
    pub fn send_from(&self, from: SocketAddr, bytes: &[u8]) -> io::Result<()> {
        self.tx
            .try_send((bytes.to_vec(), from))
            .map_err(|_| io::Error::new(io::ErrorKind::WouldBlock, "memory link full"))
    }
}

impl MemoryTransport {
    /// A connected pair with `capacity` datagrams of buffer each way (like a socket
    /// buffer: sends beyond it fail with `WouldBlock`).
    pub fn pair(
        a: SocketAddr,
        b: SocketAddr,
        capacity: usize,
    ) -> (MemoryTransport, MemoryTransport) {
        let (tx_ab, rx_ab) = mpsc::channel(capacity.max(1));
        let (tx_ba, rx_ba) = mpsc::channel(capacity.max(1));
        let end_a = MemoryTransport {
            addr: a,
            tx: tx_ab.clone(),
            rx: Mutex::new(rx_ba),
            inject: tx_ba.clone(),
        };
        let end_b = MemoryTransport {
            addr: b,
            tx: tx_ba,
            rx: Mutex::new(rx_ab),
            inject: tx_ab,
        };
        (end_a, end_b)
    }

    /// Sends into this end as if from any address.
    pub fn injector(&self) -> Injector {
        Injector {
            tx: self.inject.clone(),
        }
    }
}

impl Transport for MemoryTransport {
    async fn recv_from(&self, buf: &mut [u8]) -> io::Result<(usize, SocketAddr)> {
        let mut rx = self.rx.lock().await;
        match rx.recv().await {
            Some((bytes, from)) => {
                let n = bytes.len().min(buf.len());
                buf[..n].copy_from_slice(&bytes[..n]);
                Ok((n, from))
            }
            None => Err(io::Error::new(
                io::ErrorKind::NotConnected,
                "memory link closed",
            )),
        }
    }

    fn send_to(&self, buf: &[u8], _to: SocketAddr) -> io::Result<usize> {
        self.tx
            .try_send((buf.to_vec(), self.addr))
            .map(|_| buf.len())
            .map_err(|e| match e {
                mpsc::error::TrySendError::Full(_) => {
                    io::Error::new(io::ErrorKind::WouldBlock, "memory link full")
                }
                mpsc::error::TrySendError::Closed(_) => {
                    io::Error::new(io::ErrorKind::NotConnected, "memory link closed")
                }
            })
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        Ok(self.addr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn memory_pair_carries_datagrams_with_their_source() {
        let (a, b) = MemoryTransport::pair(
            "10.0.0.1:1".parse().unwrap(),
            "10.0.0.2:2".parse().unwrap(),
            2,
        );
        assert_eq!(a.send_to(b"one", b.local_addr().unwrap()).unwrap(), 3);
        a.send_to(b"two", "1.1.1.1:1".parse().unwrap()).unwrap();
        let e = a
            .send_to(b"three", "1.1.1.1:1".parse().unwrap())
            .unwrap_err();
        assert_eq!(
            e.kind(),
            io::ErrorKind::WouldBlock,
            "full, as a socket buffer"
        );
        let mut buf = [0u8; 2];
        let (n, from) = b.recv_from(&mut buf).await.unwrap();
        assert_eq!(
            (n, &buf[..n], from),
            (2, &b"on"[..], a.local_addr().unwrap()),
            "truncated to the buffer"
        );
        let mut buf = [0u8; 16];
        b.recv_from(&mut buf).await.unwrap();
        b.injector()
            .send_from("6.6.6.6:6".parse().unwrap(), b"x")
            .unwrap();
        let (_, from) = b.recv_from(&mut buf).await.unwrap();
        assert_eq!(from, "6.6.6.6:6".parse().unwrap());
        b.send_to(b"back", a.local_addr().unwrap()).unwrap();
        assert_eq!(
            a.recv_from(&mut buf).await.unwrap().1,
            b.local_addr().unwrap()
        );
    }

    #[tokio::test]
    async fn udp_loopback_udpin_and_udpout() {
        let server = UdpTransport::bind(&"udpin:127.0.0.1:0".parse().unwrap())
            .await
            .unwrap();
        let at = server.local_addr().unwrap();
        let client = UdpTransport::bind(&Endpoint::udpout(at)).await.unwrap();
        assert!(client.local_addr().unwrap().ip().is_unspecified());
        client.send_to(b"hello", at).unwrap();
        let mut buf = [0u8; 64];
        let (n, from) = server.recv_from(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"hello");
        assert_eq!(from.port(), client.local_addr().unwrap().port());
        let taken = UdpTransport::bind(&Endpoint::udpin(at)).await.unwrap_err();
        assert!(taken.to_string().contains("cannot bind"), "{taken}");
    }
}
