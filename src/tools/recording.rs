//! Reading SICK scanner recordings as users have them (std).
//!
//! Formats, recognised by content (then by file name):
//! - **pcapng** (Wireshark / dumpcap): Ethernet, Linux cooked (SLL) or raw-IP links, IPv4 and
//!   IPv6, TCP. Each TCP direction is reassembled by sequence number: retransmitted and
//!   overlapping bytes are dropped (counted), out-of-order segments are buffered until the gap
//!   fills; a gap that never fills is counted and the stream continues after it (the framer
//!   resynchronises). The device side is the one on port 2111/2112, else the lower port.
//! - **SICK emulator JSON** (`pcap_json_converter.py` output of `sick_scan_xd`): an array of
//!   `_source.layers.tcp` objects with `tcp.payload` (colon-separated hex, one CoLa frame) and
//!   `Timestamps.tcp.time_relative`; direction from the command type.
//! - **telegram text** (`*.telegrams.txt`): `<t_s> <A|B> <H>D|D>H> <hex frame>` lines, `#`
//!   comments.
//! - **CoLa binary records** (`*.cola.bin`): `framing u8, direction u8, t f64 LE, len u32 LE,
//!   frame`.
//! - **raw byte dump** of a serial line or socket: anything else, one device→host stream,
//!   in the protocol whose framer finds the most bytes in valid telegrams (LMS2xx with its
//!   CRC, CoLa-B with its checksum, CoLa-A that parses as a message).
//!
//! An empty file, or one that is none of these and holds no valid telegram of any protocol,
//! is an error, not an empty stream. A pcapng cut inside its last block keeps the blocks
//! before the cut and counts the bytes after it in [`ReadStats::truncated_bytes`] (the
//! caller reports them as an error).
//!
//! The result is a list of [`Chunk`]s (bytes of one stream in arrival order) and the framing
//! the bytes are in, ready to be pushed through the wire framers.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};

use crate::wire::cola::{self, ColaA, ColaB};
use crate::wire::framer::{Event, Format, Framer};
use crate::wire::lms2xx::Lms2xx;

/// Which way bytes travelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// From the scanner to the host (scans, answers).
    DeviceToHost,
    /// From the host to the scanner (requests).
    HostToDevice,
}

/// Container format of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Container {
    /// pcapng capture.
    Pcapng,
    /// SICK emulator JSON.
    SickJson,
    /// `*.telegrams.txt`.
    TelegramText,
    /// `*.cola.bin`.
    ColaBin,
    /// Raw byte dump.
    Raw,
}

/// Wire protocol of the bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// CoLa-A (ASCII, STX/ETX).
    ColaA,
    /// CoLa-B (binary).
    ColaB,
    /// LMS2xx serial telegrams.
    Lms2xx,
}

/// A piece of one byte stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Chunk {
    /// Seconds since the start of the recording.
    pub t_s: f64,
    /// Stream number (a TCP connection direction pair, or 0); a framer is reset between
    /// streams.
    pub stream: u32,
    /// Direction.
    pub direction: Direction,
    /// Protocol of these bytes.
    pub protocol: Protocol,
    /// The bytes.
    pub bytes: Vec<u8>,
}

/// What reading the container found, besides the bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReadStats {
    /// Packets / records / frames read.
    pub records: u64,
    /// TCP segments carrying payload.
    pub segments: u64,
    /// TCP segments that were entirely retransmissions (dropped).
    pub retransmitted_segments: u64,
    /// Payload bytes dropped as already received (retransmission or overlap).
    pub duplicate_bytes: u64,
    /// Segments that arrived ahead of a gap and were reordered.
    pub reordered_segments: u64,
    /// Gaps in a TCP stream that never filled (bytes lost from the capture).
    pub gaps: u64,
    /// Packets that were not TCP/IP or were cut short (skipped).
    pub skipped_packets: u64,
    /// Bytes after the last complete pcapng block: the file was cut inside a block (its
    /// header or body). Nonzero means the recording is incomplete.
    pub truncated_bytes: u64,
}

/// A recording read into memory.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Container format.
    pub container: Container,
    /// The byte chunks in time order per stream.
    pub chunks: Vec<Chunk>,
    /// Counters from reading.
    pub stats: ReadStats,
}

impl Recording {
    /// Chunks that came from the device.
    pub fn from_device(&self) -> impl Iterator<Item = &Chunk> {
        self.chunks
            .iter()
            .filter(|c| c.direction == Direction::DeviceToHost)
    }
}

/// Read a recording, recognising its format by content and name.
///
/// # Errors
/// I/O errors, or a file that claims a format (pcapng magic, JSON array) and breaks it.
pub fn read(path: &Path) -> Result<Recording> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    parse(&bytes, name).with_context(|| format!("parsing {}", path.display()))
}

/// Parse recording bytes; `name` (the file name) helps tell the text formats apart.
///
/// # Errors
/// As [`read`].
pub fn parse(bytes: &[u8], name: &str) -> Result<Recording> {
    if bytes.is_empty() {
        bail!("empty file: no recording");
    }
    if bytes.starts_with(&[0x0A, 0x0D, 0x0D, 0x0A]) {
        return pcapng(bytes);
    }
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace()).copied();
    if name.ends_with(".json") || (first == Some(b'[') && name.contains("json")) {
        return sick_json(bytes);
    }
    if name.ends_with(".telegrams.txt") {
        return telegram_text(bytes);
    }
    if name.ends_with(".cola.bin") {
        return cola_bin(bytes);
    }
    raw(bytes)
}

/// Guess the protocol of a raw byte stream.
pub fn guess_protocol(bytes: &[u8]) -> Protocol {
    if bytes.windows(5).any(|w| w == [2, 2, 2, 2, 0]) {
        Protocol::ColaB
    } else if bytes.windows(2).any(|w| w == [2, b's']) {
        Protocol::ColaA
    } else {
        Protocol::Lms2xx
    }
}

/// Bytes of a raw stream examined to tell its protocol.
const DETECT_WINDOW: usize = 1 << 20;

/// Bytes inside valid telegrams when `bytes` are framed as `F`; `valid` says whether a framed
/// telegram is one (the framers already check CRC and checksum).
fn framed_bytes<F: Format>(
    bytes: &[u8],
    storage: &mut [u8],
    valid: impl Fn(&[u8]) -> bool,
) -> usize {
    let mut fr = Framer::<F>::new(storage);
    let mut good = 0;
    let mut rest = bytes;
    loop {
        let n = fr.push(rest);
        rest = rest.get(n..).unwrap_or(&[]);
        while let Some(ev) = fr.next_event() {
            if let Event::Frame(f) = ev {
                if valid(f) {
                    good += f.len();
                }
            }
        }
        if rest.is_empty() {
            return good;
        }
    }
}

/// The protocol of a raw byte stream: the one whose framer finds the most bytes in valid
/// telegrams in the first [`DETECT_WINDOW`] bytes; `None` when no framer finds any.
pub fn detect_protocol(bytes: &[u8]) -> Option<Protocol> {
    let head = bytes.get(..DETECT_WINDOW).unwrap_or(bytes);
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let cola_ok = |framing| {
        move |f: &[u8]| {
            cola::frame_payload(framing, f)
                .and_then(cola::parse_message)
                .is_ok()
        }
    };
    let scores = [
        (
            framed_bytes::<Lms2xx>(head, &mut storage, |_| true),
            Protocol::Lms2xx,
        ),
        (
            framed_bytes::<ColaB>(head, &mut storage, cola_ok(cola::Framing::B)),
            Protocol::ColaB,
        ),
        (
            framed_bytes::<ColaA>(head, &mut storage, cola_ok(cola::Framing::A)),
            Protocol::ColaA,
        ),
    ];
    scores
        .iter()
        .filter(|(n, _)| *n > 0)
        .max_by_key(|(n, _)| *n)
        .map(|&(_, p)| p)
}

fn raw(bytes: &[u8]) -> Result<Recording> {
    let Some(protocol) = detect_protocol(bytes) else {
        bail!(
            "unrecognised recording: not pcapng, SICK emulator JSON (.json), telegram text \
             (.telegrams.txt) or CoLa records (.cola.bin), and its bytes hold no valid LMS2xx, \
             CoLa-A or CoLa-B telegram"
        );
    };
    Ok(Recording {
        container: Container::Raw,
        chunks: vec![Chunk {
            t_s: 0.0,
            stream: 0,
            direction: Direction::DeviceToHost,
            protocol,
            bytes: bytes.to_vec(),
        }],
        stats: ReadStats {
            records: 1,
            ..ReadStats::default()
        },
    })
}

/// Direction of one complete CoLa frame, from its command type.
fn frame_direction(protocol: Protocol, frame: &[u8]) -> Direction {
    let framing = if protocol == Protocol::ColaA {
        cola::Framing::A
    } else {
        cola::Framing::B
    };
    match cola::frame_payload(framing, frame).and_then(cola::parse_message) {
        Ok(m) if !m.kind.is_from_device() => Direction::HostToDevice,
        _ => Direction::DeviceToHost,
    }
}

fn frame_protocol(frame: &[u8]) -> Protocol {
    if frame.starts_with(&cola::B_MAGIC) {
        Protocol::ColaB
    } else {
        Protocol::ColaA
    }
}

fn unhex(s: &str) -> Result<Vec<u8>> {
    let s: Vec<u8> = s.bytes().filter(|&b| b != b':').collect();
    if !s.len().is_multiple_of(2) {
        bail!("odd number of hex digits");
    }
    s.chunks(2)
        .map(|c| {
            let t = std::str::from_utf8(c).map_err(|_| anyhow!("bad hex"))?;
            u8::from_str_radix(t, 16).map_err(|_| anyhow!("bad hex `{t}`"))
        })
        .collect()
}

fn sick_json(bytes: &[u8]) -> Result<Recording> {
    let v: serde_json::Value = serde_json::from_slice(bytes).context("not valid JSON")?;
    let arr = v
        .as_array()
        .ok_or_else(|| anyhow!("SICK emulator JSON must be an array"))?;
    let mut chunks = Vec::with_capacity(arr.len());
    for (i, e) in arr.iter().enumerate() {
        let tcp = e
            .pointer("/_source/layers/tcp")
            .ok_or_else(|| anyhow!("element {i}: no _source.layers.tcp"))?;
        let payload = tcp
            .get("tcp.payload")
            .and_then(|p| p.as_str())
            .ok_or_else(|| anyhow!("element {i}: no tcp.payload"))?;
        let t_s = tcp
            .pointer("/Timestamps/tcp.time_relative")
            .and_then(|t| {
                t.as_str()
                    .and_then(|s| s.parse::<f64>().ok())
                    .or_else(|| t.as_f64())
            })
            .unwrap_or(0.0);
        let frame = unhex(payload).with_context(|| format!("element {i}"))?;
        let protocol = frame_protocol(&frame);
        let direction = frame_direction(protocol, &frame);
        chunks.push(Chunk {
            t_s,
            stream: 0,
            direction,
            protocol,
            bytes: frame,
        });
    }
    if chunks.is_empty() {
        bail!("SICK emulator JSON without a single packet");
    }
    let n = chunks.len() as u64;
    Ok(Recording {
        container: Container::SickJson,
        chunks,
        stats: ReadStats {
            records: n,
            ..ReadStats::default()
        },
    })
}

/// True when `bytes` are exactly one frame by its markers and length (the checksum is left to
/// the decoders, which count a bad one).
fn complete_frame(protocol: Protocol, bytes: &[u8]) -> bool {
    match protocol {
        Protocol::ColaA => {
            bytes.len() >= 2
                && bytes.first() == Some(&0x02)
                && bytes.last() == Some(&0x03)
                && !bytes[1..bytes.len() - 1].contains(&0x03)
        }
        Protocol::ColaB => match bytes.get(4..8) {
            Some(l) if bytes.starts_with(&cola::B_MAGIC) => {
                let plen = u32::from_be_bytes([l[0], l[1], l[2], l[3]]) as usize;
                bytes.len() == 8 + plen + 1
            }
            _ => false,
        },
        Protocol::Lms2xx => true,
    }
}

fn telegram_text(bytes: &[u8]) -> Result<Recording> {
    let text = std::str::from_utf8(bytes).context("telegram text is not UTF-8")?;
    let mut chunks = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(' ').collect();
        let [t, framing, dir, hex] = f.as_slice() else {
            bail!("line {}: expected 4 fields", i + 1);
        };
        let protocol = match *framing {
            "A" => Protocol::ColaA,
            "B" => Protocol::ColaB,
            other => bail!("line {}: framing `{other}`", i + 1),
        };
        let direction = match *dir {
            "D>H" => Direction::DeviceToHost,
            "H>D" => Direction::HostToDevice,
            other => bail!("line {}: direction `{other}`", i + 1),
        };
        let bytes = unhex(hex).with_context(|| format!("line {}", i + 1))?;
        if !complete_frame(protocol, &bytes) {
            bail!(
                "line {}: not one complete CoLa-{framing} frame ({} bytes): the recording is cut or damaged",
                i + 1,
                bytes.len()
            );
        }
        chunks.push(Chunk {
            t_s: t.parse().with_context(|| format!("line {}: time", i + 1))?,
            stream: 0,
            direction,
            protocol,
            bytes,
        });
    }
    if chunks.is_empty() {
        bail!("telegram text without a single telegram line");
    }
    let n = chunks.len() as u64;
    Ok(Recording {
        container: Container::TelegramText,
        chunks,
        stats: ReadStats {
            records: n,
            ..ReadStats::default()
        },
    })
}

fn cola_bin(bytes: &[u8]) -> Result<Recording> {
    let mut chunks = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let head = bytes
            .get(at..at + 14)
            .ok_or_else(|| anyhow!("record at {at}: truncated header"))?;
        let protocol = match head[0] {
            b'A' => Protocol::ColaA,
            b'B' => Protocol::ColaB,
            other => bail!("record at {at}: framing byte {other:#04x}"),
        };
        let direction = match head[1] {
            0 => Direction::DeviceToHost,
            1 => Direction::HostToDevice,
            other => bail!("record at {at}: direction byte {other}"),
        };
        let t_s = f64::from_le_bytes(head[2..10].try_into()?);
        let len = u32::from_le_bytes(head[10..14].try_into()?) as usize;
        let frame = bytes
            .get(at + 14..at + 14 + len)
            .ok_or_else(|| anyhow!("record at {at}: truncated frame"))?;
        chunks.push(Chunk {
            t_s,
            stream: 0,
            direction,
            protocol,
            bytes: frame.to_vec(),
        });
        at += 14 + len;
    }
    let n = chunks.len() as u64;
    Ok(Recording {
        container: Container::ColaBin,
        chunks,
        stats: ReadStats {
            records: n,
            ..ReadStats::default()
        },
    })
}

// ---------------------------------------------------------------------------------------------
// pcapng

struct Interface {
    link_type: u16,
    /// Seconds per timestamp tick.
    tick_s: f64,
}

/// One TCP direction being reassembled.
struct Flow {
    stream: u32,
    direction: Direction,
    next_seq: Option<u32>,
    /// Segments ahead of `next_seq`: seq → (time, payload).
    pending: BTreeMap<u32, (f64, Vec<u8>)>,
}

/// Signed distance `a - b` in sequence space.
fn seq_diff(a: u32, b: u32) -> i64 {
    i64::from(a.wrapping_sub(b) as i32)
}

impl Flow {
    fn accept(
        &mut self,
        t_s: f64,
        seq: u32,
        payload: &[u8],
        stats: &mut ReadStats,
        out: &mut Vec<(f64, Vec<u8>)>,
    ) {
        let next = *self.next_seq.get_or_insert(seq);
        let d = seq_diff(seq, next);
        let len = payload.len() as i64;
        if d + len <= 0 {
            stats.retransmitted_segments += 1;
            stats.duplicate_bytes += payload.len() as u64;
            return;
        }
        if d > 0 {
            stats.reordered_segments += 1;
            let keep = self
                .pending
                .get(&seq)
                .is_none_or(|(_, p)| p.len() < payload.len());
            if keep {
                self.pending.insert(seq, (t_s, payload.to_vec()));
            }
            return;
        }
        let skip = (-d) as usize;
        stats.duplicate_bytes += skip as u64;
        out.push((t_s, payload[skip..].to_vec()));
        self.next_seq = Some(next.wrapping_add((len - skip as i64) as u32));
        self.drain(stats, out, false);
    }

    /// Move pending segments that now follow on; with `force`, jump over gaps.
    fn drain(&mut self, stats: &mut ReadStats, out: &mut Vec<(f64, Vec<u8>)>, force: bool) {
        loop {
            let Some(next) = self.next_seq else { return };
            let Some((&seq, _)) = self.pending.iter().min_by_key(|(&s, _)| seq_diff(s, next))
            else {
                return;
            };
            let d = seq_diff(seq, next);
            if d > 0 && !force {
                return;
            }
            let (t_s, p) = self.pending.remove(&seq).unwrap_or_default();
            if d > 0 {
                stats.gaps += 1;
                self.next_seq = Some(seq);
                out.push((t_s, p.clone()));
                self.next_seq = Some(seq.wrapping_add(p.len() as u32));
                continue;
            }
            let skip = (-d) as usize;
            if skip >= p.len() {
                stats.duplicate_bytes += p.len() as u64;
                continue;
            }
            stats.duplicate_bytes += skip as u64;
            out.push((t_s, p[skip..].to_vec()));
            self.next_seq = Some(next.wrapping_add((p.len() - skip) as u32));
        }
    }
}

/// (src addr, src port, dst addr, dst port) with addresses as 16 bytes.
type FlowKey = ([u8; 16], u16, [u8; 16], u16);

struct TcpSegment<'a> {
    key: FlowKey,
    seq: u32,
    syn: bool,
    payload: &'a [u8],
}

fn tcp_in_ip(ip: &[u8]) -> Option<TcpSegment<'_>> {
    let version = ip.first()? >> 4;
    let (src, dst, proto, l4) = match version {
        4 => {
            let ihl = usize::from(ip.first()? & 0x0F) * 4;
            let total = usize::from(u16::from_be_bytes([*ip.get(2)?, *ip.get(3)?]));
            let mut s = [0u8; 16];
            let mut d = [0u8; 16];
            s[12..].copy_from_slice(ip.get(12..16)?);
            d[12..].copy_from_slice(ip.get(16..20)?);
            let end = total.min(ip.len());
            (s, d, *ip.get(9)?, ip.get(ihl..end)?)
        }
        6 => {
            let plen = usize::from(u16::from_be_bytes([*ip.get(4)?, *ip.get(5)?]));
            let mut s = [0u8; 16];
            let mut d = [0u8; 16];
            s.copy_from_slice(ip.get(8..24)?);
            d.copy_from_slice(ip.get(24..40)?);
            let end = (40 + plen).min(ip.len());
            (s, d, *ip.get(6)?, ip.get(40..end)?)
        }
        _ => return None,
    };
    if proto != 6 {
        return None;
    }
    let sport = u16::from_be_bytes([*l4.first()?, *l4.get(1)?]);
    let dport = u16::from_be_bytes([*l4.get(2)?, *l4.get(3)?]);
    let seq = u32::from_be_bytes(l4.get(4..8)?.try_into().ok()?);
    let off = usize::from(l4.get(12)? >> 4) * 4;
    let flags = *l4.get(13)?;
    Some(TcpSegment {
        key: (src, sport, dst, dport),
        seq,
        syn: flags & 0x02 != 0,
        payload: l4.get(off..)?,
    })
}

fn ip_in_link(link_type: u16, frame: &[u8]) -> Option<&[u8]> {
    match link_type {
        1 => {
            // Ethernet, with up to two VLAN tags.
            let mut et = u16::from_be_bytes([*frame.get(12)?, *frame.get(13)?]);
            let mut at = 14;
            while et == 0x8100 || et == 0x88A8 {
                et = u16::from_be_bytes([*frame.get(at + 2)?, *frame.get(at + 3)?]);
                at += 4;
            }
            matches!(et, 0x0800 | 0x86DD)
                .then(|| frame.get(at..))
                .flatten()
        }
        101 | 228 | 229 => Some(frame),
        113 => frame.get(16..),
        276 => frame.get(20..),
        0 => frame.get(4..),
        _ => None,
    }
}

fn pcapng(bytes: &[u8]) -> Result<Recording> {
    let mut stats = ReadStats::default();
    let mut le = true;
    let mut interfaces: Vec<Interface> = Vec::new();
    let mut flows: HashMap<FlowKey, Flow> = HashMap::new();
    let mut out: Vec<Chunk> = Vec::new();
    let mut t0: Option<f64> = None;
    let mut at = 0usize;
    let rd32 = |b: &[u8], le: bool| -> u32 {
        let a: [u8; 4] = b.try_into().unwrap_or([0; 4]);
        if le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        }
    };
    let rd16 = |b: &[u8], le: bool| -> u16 {
        let a: [u8; 2] = b.try_into().unwrap_or([0; 2]);
        if le {
            u16::from_le_bytes(a)
        } else {
            u16::from_be_bytes(a)
        }
    };
    while at < bytes.len() {
        let Some(head) = bytes.get(at..at + 12) else {
            // Cut inside a block header.
            stats.truncated_bytes = (bytes.len() - at) as u64;
            break;
        };
        let btype_raw = &head[0..4];
        if btype_raw == [0x0A, 0x0D, 0x0D, 0x0A] {
            let magic = &head[8..12];
            le = match magic {
                [0x4D, 0x3C, 0x2B, 0x1A] => true,
                [0x1A, 0x2B, 0x3C, 0x4D] => false,
                _ => bail!("pcapng: bad byte-order magic at {at}"),
            };
            interfaces.clear();
        }
        let btype = rd32(btype_raw, le);
        let blen = rd32(&head[4..8], le) as usize;
        if blen < 12 || !blen.is_multiple_of(4) {
            bail!("pcapng: bad block length {blen} at offset {at}");
        }
        let Some(block) = bytes.get(at..at.saturating_add(blen)) else {
            // Cut inside a block body.
            stats.truncated_bytes = (bytes.len() - at) as u64;
            break;
        };
        let body = block.get(8..blen - 4).unwrap_or(&[]);
        match btype {
            1 => {
                let link_type = rd16(body.get(0..2).unwrap_or(&[0, 0]), le);
                let mut tick_s = 1e-6;
                // Options after link type (2), reserved (2), snaplen (4).
                let mut o = 8;
                while o + 4 <= body.len() {
                    let code = rd16(body.get(o..o + 2).unwrap_or(&[]), le);
                    let olen = rd16(body.get(o + 2..o + 4).unwrap_or(&[]), le) as usize;
                    if code == 0 {
                        break;
                    }
                    if code == 9 && olen >= 1 {
                        let r = body.get(o + 4).copied().unwrap_or(6);
                        tick_s = if r & 0x80 != 0 {
                            2f64.powi(-i32::from(r & 0x7F))
                        } else {
                            10f64.powi(-i32::from(r))
                        };
                    }
                    o += 4 + olen.div_ceil(4) * 4;
                }
                interfaces.push(Interface { link_type, tick_s });
            }
            6 | 3 | 2 => {
                stats.records += 1;
                let (iface, t, data) = if btype == 3 {
                    let orig = rd32(body.get(0..4).unwrap_or(&[0; 4]), le) as usize;
                    (
                        0usize,
                        None,
                        body.get(4..4 + orig.min(body.len().saturating_sub(4)))
                            .unwrap_or(&[]),
                    )
                } else {
                    let iface = if btype == 6 {
                        rd32(body.get(0..4).unwrap_or(&[0xFF; 4]), le) as usize
                    } else {
                        rd16(body.get(0..2).unwrap_or(&[0xFF; 2]), le) as usize
                    };
                    let hi = u64::from(rd32(body.get(4..8).unwrap_or(&[0; 4]), le));
                    let lo = u64::from(rd32(body.get(8..12).unwrap_or(&[0; 4]), le));
                    let cap = rd32(body.get(12..16).unwrap_or(&[0; 4]), le) as usize;
                    (
                        iface,
                        Some((hi << 32) | lo),
                        body.get(20..20usize.saturating_add(cap)).unwrap_or(&[]),
                    )
                };
                let Some(ifc) = interfaces.get(iface) else {
                    stats.skipped_packets += 1;
                    at += blen;
                    continue;
                };
                let t_abs = t.map_or(0.0, |t| t as f64 * ifc.tick_s);
                let t_s = t_abs - *t0.get_or_insert(t_abs);
                let Some(seg) = ip_in_link(ifc.link_type, data).and_then(tcp_in_ip) else {
                    stats.skipped_packets += 1;
                    at += blen;
                    continue;
                };
                let n_flows = flows.len() as u32;
                let flow = flows.entry(seg.key).or_insert_with(|| {
                    let (_, sport, _, dport) = seg.key;
                    let device_ports = [cola::PORT_A, cola::PORT_B];
                    let from_device = device_ports.contains(&sport)
                        || (!device_ports.contains(&dport) && sport < dport);
                    Flow {
                        stream: n_flows,
                        direction: if from_device {
                            Direction::DeviceToHost
                        } else {
                            Direction::HostToDevice
                        },
                        next_seq: None,
                        pending: BTreeMap::new(),
                    }
                });
                if seg.syn {
                    flow.next_seq = Some(seg.seq.wrapping_add(1));
                    flow.pending.clear();
                }
                if seg.payload.is_empty() {
                    at += blen;
                    continue;
                }
                stats.segments += 1;
                let mut pieces = Vec::new();
                flow.accept(t_s, seg.seq, seg.payload, &mut stats, &mut pieces);
                for (t, b) in pieces {
                    let protocol = guess_protocol(&b);
                    out.push(Chunk {
                        t_s: t,
                        stream: flow.stream,
                        direction: flow.direction,
                        protocol,
                        bytes: b,
                    });
                }
            }
            _ => {}
        }
        at += blen;
    }
    // Flush what is still waiting behind gaps.
    let mut keys: Vec<FlowKey> = flows.keys().copied().collect();
    keys.sort_by_key(|k| flows.get(k).map_or(0, |f| f.stream));
    for k in keys {
        if let Some(flow) = flows.get_mut(&k) {
            let mut pieces = Vec::new();
            flow.drain(&mut stats, &mut pieces, true);
            for (t, b) in pieces {
                let protocol = guess_protocol(&b);
                out.push(Chunk {
                    t_s: t,
                    stream: flow.stream,
                    direction: flow.direction,
                    protocol,
                    bytes: b,
                });
            }
        }
    }
    // One protocol per stream: the first chunk that shows a CoLa marker decides.
    let mut per_stream: HashMap<u32, Protocol> = HashMap::new();
    for c in &out {
        let p = guess_protocol(&c.bytes);
        if p != Protocol::Lms2xx {
            per_stream.entry(c.stream).or_insert(p);
        }
    }
    for c in &mut out {
        c.protocol = per_stream
            .get(&c.stream)
            .copied()
            .unwrap_or(Protocol::ColaB);
    }
    Ok(Recording {
        container: Container::Pcapng,
        chunks: out,
        stats,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal little-endian pcapng with one Ethernet interface and the given TCP segments
    /// (seq, payload) from 192.168.0.1:2112 to 192.168.0.2:40000.
    pub(crate) fn synth_pcapng(segments: &[(u32, &[u8])]) -> Vec<u8> {
        let mut f = Vec::new();
        let block = |f: &mut Vec<u8>, t: u32, body: &[u8]| {
            let pad = (4 - body.len() % 4) % 4;
            let len = (12 + body.len() + pad) as u32;
            f.extend_from_slice(&t.to_le_bytes());
            f.extend_from_slice(&len.to_le_bytes());
            f.extend_from_slice(body);
            f.extend(std::iter::repeat_n(0u8, pad));
            f.extend_from_slice(&len.to_le_bytes());
        };
        let mut shb = vec![0x4D, 0x3C, 0x2B, 0x1A, 1, 0, 0, 0];
        shb.extend_from_slice(&u64::MAX.to_le_bytes());
        block(&mut f, 0x0A0D0D0A, &shb);
        let mut idb = vec![1, 0, 0, 0];
        idb.extend_from_slice(&0x40000u32.to_le_bytes());
        block(&mut f, 1, &idb);
        for (i, (seq, payload)) in segments.iter().enumerate() {
            let mut pkt = vec![0u8; 12];
            pkt.extend_from_slice(&[0x08, 0x00]);
            let total = (20 + 20 + payload.len()) as u16;
            let mut ip = vec![
                0x45, 0, 0, 0, 0, 0, 0, 0, 64, 6, 0, 0, 192, 168, 0, 1, 192, 168, 0, 2,
            ];
            ip[2..4].copy_from_slice(&total.to_be_bytes());
            pkt.extend_from_slice(&ip);
            let mut tcp = vec![0u8; 20];
            tcp[0..2].copy_from_slice(&2112u16.to_be_bytes());
            tcp[2..4].copy_from_slice(&40000u16.to_be_bytes());
            tcp[4..8].copy_from_slice(&seq.to_be_bytes());
            tcp[12] = 5 << 4;
            tcp[13] = 0x18;
            pkt.extend_from_slice(&tcp);
            pkt.extend_from_slice(payload);
            let mut epb = Vec::new();
            epb.extend_from_slice(&0u32.to_le_bytes());
            let ts = 1_000_000u64 * (i as u64 + 1);
            epb.extend_from_slice(&((ts >> 32) as u32).to_le_bytes());
            epb.extend_from_slice(&(ts as u32).to_le_bytes());
            epb.extend_from_slice(&(pkt.len() as u32).to_le_bytes());
            epb.extend_from_slice(&(pkt.len() as u32).to_le_bytes());
            epb.extend_from_slice(&pkt);
            block(&mut f, 6, &epb);
        }
        f
    }

    fn stream_of(r: &Recording) -> Vec<u8> {
        r.chunks
            .iter()
            .flat_map(|c| c.bytes.iter().copied())
            .collect()
    }

    #[test]
    fn tcp_reassembly_drops_retransmissions_and_reorders() {
        let segs: &[(u32, &[u8])] = &[
            (1000, b"abcd"),
            (1004, b"efgh"),
            (1004, b"efgh"),   // full retransmission
            (1012, b"mnop"),   // ahead of a gap
            (1006, b"ghijkl"), // overlaps 2 bytes, fills the gap
            (1016, b"q"),
        ];
        let r = parse(&synth_pcapng(segs), "x.pcapng").unwrap();
        assert_eq!(r.container, Container::Pcapng);
        assert_eq!(stream_of(&r), b"abcdefghijklmnopq");
        assert_eq!(r.stats.segments, 6);
        assert_eq!(r.stats.retransmitted_segments, 1);
        assert_eq!(r.stats.duplicate_bytes, 4 + 2);
        assert_eq!(r.stats.reordered_segments, 1);
        assert_eq!(r.stats.gaps, 0);
        assert!(r
            .chunks
            .iter()
            .all(|c| c.direction == Direction::DeviceToHost));
        assert!((r.chunks[1].t_s - 1.0).abs() < 1e-9, "{}", r.chunks[1].t_s);
    }

    #[test]
    fn a_gap_that_never_fills_is_counted() {
        let segs: &[(u32, &[u8])] = &[(0xFFFF_FFFE, b"ab"), (0xFFFF_FFFE, b"abcd"), (6, b"xy")];
        let r = parse(&synth_pcapng(segs), "x.pcapng").unwrap();
        // Sequence numbers wrap; "cd" extends the first segment; "xy" comes after a gap.
        assert_eq!(stream_of(&r), b"abcdxy");
        assert_eq!(r.stats.gaps, 1);
    }

    #[test]
    fn broken_containers_are_errors() {
        let mut p = synth_pcapng(&[(1, b"a")]);
        p.truncate(p.len() - 3);
        // Cut inside the last block: kept up to the cut, the rest counted as truncated.
        assert_eq!(parse(&p, "x.pcapng").unwrap().stats.truncated_bytes, 85);
        // A block length below 12 is malformed, not cut.
        let mut p = synth_pcapng(&[]);
        p.extend_from_slice(&[6, 0, 0, 0, 8, 0, 0, 0, 8, 0, 0, 0]);
        assert!(parse(&p, "x.pcapng").is_err());
        assert!(parse(b"[{\"x\":1}]", "a.json").is_err());
        assert!(parse(b"{}", "a.json").is_err());
        assert!(parse(b"0.1 C D>H 02\n", "a.telegrams.txt").is_err());
        assert!(parse(b"B\x00", "a.cola.bin").is_err());
    }

    /// A little-endian pcapng: section header, one Ethernet interface, then `blocks`
    /// (type, body) appended as is.
    fn pcapng_with(blocks: &[(u32, &[u8])]) -> Vec<u8> {
        let mut f = synth_pcapng(&[]);
        for (t, body) in blocks {
            let len = (12 + body.len()) as u32;
            f.extend_from_slice(&t.to_le_bytes());
            f.extend_from_slice(&len.to_le_bytes());
            f.extend_from_slice(body);
            f.extend_from_slice(&len.to_le_bytes());
        }
        f
    }

    #[test]
    fn blocks_of_length_12_are_skipped_not_a_panic() {
        // Enhanced, simple and obsolete packet blocks with no body at all: the block length
        // 12 that made `scan-dump` index past the body.
        for t in [6u32, 3, 2] {
            let r = parse(&pcapng_with(&[(t, &[])]), "x.pcapng").unwrap();
            assert_eq!(r.stats.records, 1, "block type {t}");
            assert!(r.chunks.is_empty());
            assert_eq!(r.stats.truncated_bytes, 0);
        }
        // An interface block with no body, and short bodies of every length below a header.
        for n in 0..20usize {
            let body = vec![0u8; n & !3];
            assert!(parse(&pcapng_with(&[(1, &body), (6, &body)]), "x.pcapng").is_ok());
        }
    }

    #[test]
    fn a_pcapng_cut_inside_a_block_counts_the_leftover() {
        let full = synth_pcapng(&[(1, b"abcd"), (5, b"efgh")]);
        let whole = parse(&full, "x.pcapng").unwrap();
        assert_eq!(whole.stats.truncated_bytes, 0);
        // Every cut that is not at the end leaves bytes of a block behind.
        let block_ends: Vec<usize> = {
            let mut at = 0;
            let mut v = Vec::new();
            while at < full.len() {
                at += u32::from_le_bytes(full[at + 4..at + 8].try_into().unwrap()) as usize;
                v.push(at);
            }
            v
        };
        for cut in 1..full.len() {
            if cut < 4 {
                continue; // not even a pcapng magic: another format
            }
            match parse(&full[..cut], "x.pcapng") {
                Ok(r) if block_ends.contains(&cut) => assert_eq!(r.stats.truncated_bytes, 0),
                Ok(r) => assert_eq!(
                    r.stats.truncated_bytes as usize,
                    cut - block_ends
                        .iter()
                        .filter(|&&e| e < cut)
                        .max()
                        .copied()
                        .unwrap_or(0),
                    "cut at {cut}"
                ),
                Err(e) => panic!("cut at {cut}: {e}"),
            }
        }
    }

    #[test]
    fn empty_and_unknown_files_are_errors() {
        assert!(parse(b"", "x.bin").is_err());
        assert!(parse(b"hello world, no telegram here\n", "notes.txt").is_err());
        let noise: Vec<u8> = (0..4096u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        assert!(parse(&noise, "noise.bin").is_err());
        // A raw stream of real telegrams is still a raw stream.
        let b0 = [0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A];
        let r = parse(&b0, "serial.bin").unwrap();
        assert_eq!(
            (r.container, r.chunks[0].protocol),
            (Container::Raw, Protocol::Lms2xx)
        );
    }

    #[test]
    fn a_telegram_line_cut_short_is_an_error() {
        let line = b"0.25 B D>H 02020202000000014141\n";
        assert!(parse(line, "y.telegrams.txt").is_ok());
        assert!(parse(b"0.25 B D>H 020202020000000141\n", "y.telegrams.txt").is_err());
        assert!(parse(b"0.25 A H>D 02734e\n", "y.telegrams.txt").is_err());
    }

    #[test]
    fn json_and_text_formats() {
        let json = br#"[{"_source":{"layers":{"tcp":{"tcp.payload":"02:73:52:4e:20:61:03","Timestamps":{"tcp.time_relative":"0.5"}}}}},
                        {"_source":{"layers":{"tcp":{"tcp.payload":"02:73:52:41:20:61:20:31:03"}}}}]"#;
        let r = parse(json, "x.pcapng.json").unwrap();
        assert_eq!(r.chunks.len(), 2);
        assert_eq!(r.chunks[0].direction, Direction::HostToDevice);
        assert_eq!(r.chunks[1].direction, Direction::DeviceToHost);
        assert_eq!(r.chunks[0].protocol, Protocol::ColaA);
        assert_eq!(r.chunks[0].t_s, 0.5);
        let txt = b"# c\n0.25 B D>H 02020202000000014141\n";
        let r = parse(txt, "y.telegrams.txt").unwrap();
        assert_eq!(r.chunks[0].bytes.len(), 10);
        assert_eq!(r.chunks[0].protocol, Protocol::ColaB);
        // An ACK and the start of a telegram, no complete one: not a recording.
        assert!(parse(&[0x06, 0x02, 0x80, 0x01, 0x00], "serial.bin").is_err());
        let mut raw = vec![0x06];
        raw.extend_from_slice(&[0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A]);
        let raw = parse(&raw, "serial.bin").unwrap();
        assert_eq!(raw.container, Container::Raw);
        assert_eq!(raw.chunks[0].protocol, Protocol::Lms2xx);
    }
}
