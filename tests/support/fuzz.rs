//! What the fuzz harnesses of the daemon's input surfaces share
//! (`tests/fuzz_rpc.rs`, `tests/fuzz_streams.rs`): the run's size and seed
//! (`MOTION_FUZZ_ITERS`, `MOTION_FUZZ_SEED`), a raw-bytes gRPC codec so any
//! bytes reach the server's decoder, structure-aware generation of any
//! `motion.v1` message from its descriptor, byte-level mutation, the kept
//! corpus under `tests/fuzz/`, the per-surface tally of answers by code,
//! and a robot double that checks every setpoint it is sent.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use motion_testkit::Rng;
use prost_reflect::{
    DescriptorPool, DynamicMessage, Kind, MessageDescriptor, MethodDescriptor, Value,
};
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::transport::Channel;
use tonic::{Code, Status};

/// Iterations and seed of a run: `MOTION_FUZZ_ITERS` (a count per surface,
/// scaled by each harness) and `MOTION_FUZZ_SEED`, or the defaults.
pub fn settings(default_iters: usize, default_seed: u64) -> (usize, u64) {
    let iters = std::env::var("MOTION_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_iters);
    let seed = std::env::var("MOTION_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_seed);
    (iters, seed)
}

/// Codes that are never a right answer to a client's input: the daemon
/// failed (INTERNAL, UNKNOWN, DATA_LOSS) or was not there (UNAVAILABLE).
pub fn is_server_fault(code: Code) -> bool {
    matches!(
        code,
        Code::Internal | Code::Unknown | Code::DataLoss | Code::Unavailable
    )
}

static PANICS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// Panics in this process so far, the in-process daemon's included (a
/// handler's spawned task that panics ends its stream quietly: the
/// answer alone does not show it). Installs the counting hook at the
/// first call; the default hook still prints each one.
pub fn panics() -> usize {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            PANICS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            default(info);
        }));
    });
    PANICS.load(std::sync::atomic::Ordering::SeqCst)
}

/// The codec of the raw calls: a request is the bytes given, a response
/// the bytes received, so the server decodes what the fuzzer wrote.
#[derive(Debug, Clone, Copy, Default)]
pub struct RawCodec;

/// Both halves of [`RawCodec`].
#[derive(Debug, Clone, Copy, Default)]
pub struct RawBytes;

impl Encoder for RawBytes {
    type Item = Vec<u8>;
    type Error = Status;
    fn encode(&mut self, item: Vec<u8>, dst: &mut EncodeBuf<'_>) -> Result<(), Status> {
        bytes::BufMut::put_slice(dst, &item);
        Ok(())
    }
}

impl Decoder for RawBytes {
    type Item = Vec<u8>;
    type Error = Status;
    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<Vec<u8>>, Status> {
        let n = bytes::Buf::remaining(src);
        Ok(Some(bytes::Buf::copy_to_bytes(src, n).to_vec()))
    }
}

impl Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawBytes;
    type Decoder = RawBytes;
    fn encoder(&mut self) -> RawBytes {
        RawBytes
    }
    fn decoder(&mut self) -> RawBytes {
        RawBytes
    }
}

/// The descriptors of every `motion.v1` message and service.
pub fn pool() -> DescriptorPool {
    DescriptorPool::decode(motion_proto::FILE_DESCRIPTOR_SET).expect("motion.v1 descriptors")
}

/// Every RPC of every `motion.v1` service, in the files' order.
pub fn methods(pool: &DescriptorPool) -> Vec<MethodDescriptor> {
    pool.services()
        .filter(|s| s.package_name() == "motion.v1")
        .flat_map(|s| s.methods().collect::<Vec<_>>())
        .collect()
}

/// `/motion.v1.Service/Method`.
pub fn path(m: &MethodDescriptor) -> String {
    format!("/{}/{}", m.parent_service().full_name(), m.name())
}

/// How a raw call ended: its status (OK or not) and the messages read.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub code: Code,
    pub message: String,
    /// Response messages read before the end (or before the harness
    /// stopped reading an endless stream).
    pub received: usize,
}

/// Sends `messages` (encoded requests, any bytes) as one call of `method`
/// with `token` as bearer, whatever its streaming kind (a unary or
/// server-streaming call sends the first message only); reads a response
/// stream for at most `read_for` or 32 messages. `None` if the call did
/// not end within `limit` (a hang).
pub async fn raw_call(
    channel: Channel,
    method: &MethodDescriptor,
    messages: Vec<Vec<u8>>,
    token: Option<&str>,
    read_for: std::time::Duration,
    limit: std::time::Duration,
) -> Option<Outcome> {
    let fut = async move {
        let mut grpc = tonic::client::Grpc::new(channel);
        grpc.ready()
            .await
            .map_err(|e| Status::unavailable(e.to_string()))?;
        let p: http::uri::PathAndQuery = path(method).parse().expect("path");
        fn auth<T>(mut req: tonic::Request<T>, token: Option<&str>) -> tonic::Request<T> {
            if let Some(t) = token
                && let Ok(v) = t.parse()
            {
                req.metadata_mut().insert("authorization", v);
            }
            req
        }
        let first = messages.first().cloned().unwrap_or_default();
        let streaming = match (method.is_client_streaming(), method.is_server_streaming()) {
            (false, false) => {
                grpc.unary(auth(tonic::Request::new(first), token), p, RawCodec)
                    .await?;
                return Ok(1);
            }
            (true, false) => {
                grpc.client_streaming(
                    auth(tonic::Request::new(tokio_stream::iter(messages)), token),
                    p,
                    RawCodec,
                )
                .await?;
                return Ok(1);
            }
            (false, true) => {
                grpc.server_streaming(auth(tonic::Request::new(first), token), p, RawCodec)
                    .await?
            }
            (true, true) => {
                grpc.streaming(
                    auth(tonic::Request::new(tokio_stream::iter(messages)), token),
                    p,
                    RawCodec,
                )
                .await?
            }
        };
        let mut stream = streaming.into_inner();
        let mut received = 0;
        let until = tokio::time::Instant::now() + read_for;
        while received < 32 {
            match tokio::time::timeout_at(until, stream.message()).await {
                Err(_) | Ok(Ok(None)) => break,
                Ok(Ok(Some(_))) => received += 1,
                Ok(Err(e)) => return Err(e),
            }
        }
        Ok::<usize, Status>(received)
    };
    let r = tokio::time::timeout(limit, fut).await.ok()?;
    Some(match r {
        Ok(received) => Outcome {
            code: Code::Ok,
            message: String::new(),
            received,
        },
        Err(s) => Outcome {
            code: s.code(),
            message: s.message().to_owned(),
            received: 0,
        },
    })
}

/// Answers by code, per surface, for the report of a run.
#[derive(Debug, Default)]
pub struct Tally {
    counts: BTreeMap<String, BTreeMap<String, usize>>,
}

impl Tally {
    pub fn add(&mut self, surface: &str, code: Code) {
        *self
            .counts
            .entry(surface.to_owned())
            .or_default()
            .entry(format!("{code:?}"))
            .or_default() += 1;
    }

    /// Inputs sent on `surface` so far.
    pub fn total(&self, surface: &str) -> usize {
        self.counts.get(surface).map_or(0, |c| c.values().sum())
    }

    /// One line per surface: inputs, then the answers by code.
    pub fn print(&self, title: &str) {
        let all: usize = self.counts.values().flat_map(|c| c.values()).sum();
        println!("{title}: {all} inputs");
        for (surface, codes) in &self.counts {
            let n: usize = codes.values().sum();
            let by: Vec<String> = codes.iter().map(|(c, k)| format!("{c} {k}")).collect();
            println!("  {surface}: {n} inputs: {}", by.join(", "));
        }
    }
}

/// Numbers at or past the edges a handler must survive.
pub const EDGE_F64: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1e-300,
    -1e-300,
    1e300,
    -1e300,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MIN_POSITIVE,
    f64::MAX,
    f64::MIN,
    f64::EPSILON,
    4.9e-324,
    1e9,
    -1e9,
    1e-9,
    1000.0,
    1e6,
];

/// A number: an edge (probability `r.edge`) or a plausible one.
pub fn number(r: &mut Rng) -> f64 {
    if r.chance(r.edge) {
        *r.pick(EDGE_F64)
    } else {
        (r.unit() * 2.0 - 1.0) * 10f64.powi(r.below(7) as i32 - 3)
    }
}

fn int(r: &mut Rng) -> i64 {
    const EDGES: &[i64] = &[
        0,
        1,
        -1,
        2,
        100,
        1000,
        65535,
        i32::MAX as i64,
        i32::MIN as i64,
        u32::MAX as i64,
        i64::MAX,
        i64::MIN,
    ];
    if r.chance(r.edge) {
        *r.pick(EDGES)
    } else {
        r.below(2000) as i64
    }
}

/// Strings at the edges: empty, huge, unicode, NUL, control characters,
/// separators and paths.
fn edge_string(r: &mut Rng) -> String {
    match r.below(14) {
        0 => String::new(),
        1 => "x".repeat(129),
        2 => "é€𝄞\u{202e}ﬁ".into(),
        3 => "a\0b".into(),
        4 => "\n\r\t\u{7f}".into(),
        5 => "../../etc/passwd".into(),
        6 => "knee@1".into(),
        7 => " sim ".into(),
        8 => "a,b".into(),
        9 => "%s%n{}".into(),
        10 => "x".repeat(65),
        11 => "\u{10ffff}".repeat(40),
        12 => "-lead".into(),
        _ => "y".repeat(if r.chance(0.1) { 5 << 20 } else { 70_000 }),
    }
}

/// Generates random messages of any `motion.v1` type: every field set at
/// random (edge numbers, edge strings, unknown enum values, repeated
/// fields of 0–4 items or, rarely, far past any limit), strings drawn
/// mostly from `names` (the names the harness created, so a request can
/// reach past the "not found" checks).
#[derive(Debug, Clone)]
pub struct Generator {
    pub names: Vec<String>,
}

impl Generator {
    pub fn string(&self, r: &mut Rng) -> String {
        if r.chance(r.edge) {
            edge_string(r)
        } else {
            r.pick(&self.names).clone()
        }
    }

    fn scalar(&self, kind: &Kind, r: &mut Rng, depth: usize) -> Value {
        match kind {
            Kind::Double => Value::F64(number(r)),
            Kind::Float => Value::F32(number(r) as f32),
            Kind::Int32 | Kind::Sint32 | Kind::Sfixed32 => Value::I32(int(r) as i32),
            Kind::Int64 | Kind::Sint64 | Kind::Sfixed64 => Value::I64(int(r)),
            Kind::Uint32 | Kind::Fixed32 => Value::U32(int(r) as u32),
            Kind::Uint64 | Kind::Fixed64 => Value::U64(int(r) as u64),
            Kind::Bool => Value::Bool(r.chance(0.5)),
            Kind::String => Value::String(self.string(r)),
            Kind::Bytes => Value::Bytes(
                (0..r.below(64))
                    .map(|_| r.next_u64() as u8)
                    .collect::<Vec<u8>>()
                    .into(),
            ),
            Kind::Enum(e) => {
                let known: Vec<i32> = e.values().map(|v| v.number()).collect();
                if r.chance(r.edge) {
                    Value::EnumNumber(*r.pick(&[-1, 99, i32::MAX, i32::MIN, known.len() as i32]))
                } else {
                    Value::EnumNumber(*r.pick(&known))
                }
            }
            Kind::Message(m) => Value::Message(self.message(m, r, depth + 1)),
        }
    }

    /// A random message of type `desc`.
    pub fn message(&self, desc: &MessageDescriptor, r: &mut Rng, depth: usize) -> DynamicMessage {
        let mut msg = DynamicMessage::new(desc.clone());
        // One member of each oneof.
        let mut oneof_done: Vec<String> = Vec::new();
        for field in desc.fields() {
            if let Some(o) = field.containing_oneof()
                && !o.is_synthetic()
            {
                if oneof_done.contains(&o.name().to_owned()) || r.chance(0.4) {
                    continue;
                }
                oneof_done.push(o.name().to_owned());
            }
            // Optional fields and nested messages are often left out.
            if (field.supports_presence() || depth > 3) && r.chance(0.3) {
                continue;
            }
            if depth > 6 {
                continue;
            }
            let kind = field.kind();
            let v = if field.is_list() {
                let n = if r.chance(r.edge / 4.0) {
                    *r.pick(&[100, 257, 1000, 70_000])
                } else {
                    r.below(5)
                };
                let n = if matches!(kind, Kind::Message(_)) {
                    n.min(300)
                } else {
                    n
                };
                Value::List((0..n).map(|_| self.scalar(&kind, r, depth)).collect())
            } else if field.is_map() {
                continue;
            } else {
                self.scalar(&kind, r, depth)
            };
            msg.set_field(&field, v);
        }
        msg
    }
}

/// A valid encoded message mutated at the byte level: bits flipped,
/// bytes inserted, removed or duplicated, lengths and varints made huge,
/// unknown or wrong-typed fields appended, truncated, or spliced with
/// `other`.
pub fn mutate(r: &mut Rng, valid: &[u8], other: &[u8]) -> Vec<u8> {
    let mut s = valid.to_vec();
    for _ in 0..=r.below(3) {
        let len = s.len().max(1);
        match r.below(11) {
            0 => {
                if !s.is_empty() {
                    let i = r.below(s.len());
                    s[i] ^= 1 << r.below(8);
                }
            }
            1 => {
                if !s.is_empty() {
                    let i = r.below(s.len());
                    s[i] = r.next_u64() as u8;
                }
            }
            2 => {
                let i = r.below(len);
                let n = r.below(16);
                s.drain(i.min(s.len())..(i + n).min(s.len()));
            }
            3 => {
                let i = r.below(len).min(s.len());
                let bytes: Vec<u8> = (0..1 + r.below(8)).map(|_| r.next_u64() as u8).collect();
                s.splice(i..i, bytes);
            }
            4 => {
                // A huge varint (a length or a number) at a random place.
                let i = r.below(len).min(s.len());
                const HUGE: [&[u8]; 3] = [
                    &[0xff, 0xff, 0xff, 0xff, 0x0f],
                    &[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01],
                    &[
                        0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x01,
                    ],
                ];
                let huge = HUGE[r.below(HUGE.len())];
                s.splice(i..i, huge.iter().copied());
            }
            5 => {
                // An unknown field of every wire type.
                let tag = (1 + r.below(60) as u64) << 3 | r.below(6) as u64;
                let mut buf = Vec::new();
                prost::encoding::encode_varint(tag, &mut buf);
                buf.extend((0..r.below(9)).map(|_| r.next_u64() as u8));
                s.extend(buf);
            }
            6 => s.truncate(r.below(len)),
            7 => {
                // A range repeated (a repeated field, or a field twice).
                if !s.is_empty() {
                    let a = r.below(s.len());
                    let b = (a + 1 + r.below(32)).min(s.len());
                    let copy = s[a..b].to_vec();
                    let most = if r.chance(0.05) { 2000 } else { 3 };
                    for _ in 0..1 + r.below(most) {
                        s.extend_from_slice(&copy);
                    }
                }
            }
            8 => {
                let cut = r.below(other.len().max(1)).min(other.len());
                s.extend_from_slice(&other[cut..]);
            }
            9 => {
                // A field's length prefix nudged by one (or set past the end).
                if let Some(i) = (0..s.len()).find(|&i| s[i] & 7 == 2 && i + 1 < s.len()) {
                    s[i + 1] = s[i + 1].wrapping_add(*r.pick(&[1u8, 255, 127]));
                }
            }
            _ => {
                // Raw bytes, not a message at all.
                s = (0..r.below(64)).map(|_| r.next_u64() as u8).collect();
            }
        }
    }
    s
}

/// Encodes a message of any type.
pub fn encode(m: &impl prost::Message) -> Vec<u8> {
    m.encode_to_vec()
}

/// `tests/fuzz/` of this crate.
pub fn corpus_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz")
}

/// The messages of one kept input: each as a little-endian u32 length
/// and its bytes.
pub fn frame(messages: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for m in messages {
        out.extend((m.len() as u32).to_le_bytes());
        out.extend(m);
    }
    out
}

/// The messages of a kept input ([`frame`]'s inverse; a short tail is
/// dropped).
pub fn unframe(bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut at = 0;
    while at + 4 <= bytes.len() {
        let n = u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        at += 4;
        let end = (at + n).min(bytes.len());
        out.push(bytes[at..end].to_vec());
        at = end;
    }
    out
}

/// The kept inputs of `dir` (seeds and regressions, sorted by path), as
/// `(name, messages)`.
pub fn load_corpus(dir: &Path) -> Vec<(String, Vec<Vec<u8>>)> {
    let mut files: Vec<PathBuf> = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "bin") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let name = p
                .strip_prefix(dir)
                .unwrap_or(&p)
                .to_string_lossy()
                .into_owned();
            (name, unframe(&std::fs::read(&p).expect("read corpus file")))
        })
        .collect()
}

/// Keeps a failing input as `tests/fuzz/regressions/<surface>/<hash>.bin`
/// (commit it: it is replayed first by every later run); returns its path.
/// At most [`KEEP_PER_SURFACE`] new files per surface and run: one class
/// of bug fails hundreds of inputs, and a few of them make the regression.
pub fn keep_failure(surface: &str, messages: &[Vec<u8>]) -> PathBuf {
    static KEPT: Mutex<BTreeMap<String, usize>> = Mutex::new(BTreeMap::new());
    let bytes = frame(messages);
    // FNV-1a: a stable name for the same input.
    let h = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    });
    let dir = corpus_root().join("regressions").join(surface);
    let p = dir.join(format!("{h:016x}.bin"));
    let mut kept = KEPT.lock().expect("kept");
    let n = kept.entry(surface.to_owned()).or_default();
    if *n < KEEP_PER_SURFACE && !p.exists() {
        *n += 1;
        std::fs::create_dir_all(&dir).expect("regression dir");
        std::fs::write(&p, bytes).expect("write regression");
    }
    p
}

/// New regression files per surface and run ([`keep_failure`]).
pub const KEEP_PER_SURFACE: usize = 3;

/// A joint's limits as the robot double checks them.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub lower: f64,
    pub upper: f64,
}

/// Every setpoint a robot received that it must never get: a non-finite
/// value, a position outside its joint's limits, or the wrong length.
#[derive(Debug, Clone, Default)]
pub struct SetpointCheck {
    pub violations: Arc<Mutex<Vec<String>>>,
    pub checked: Arc<std::sync::atomic::AtomicU64>,
}

impl SetpointCheck {
    /// Checks one setpoint against `limits` (one per joint).
    pub fn check(&self, sp: &motion_proto::v1::Setpoint, limits: &[Limits], context: &str) {
        self.checked
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let bad = sp.position.len() != limits.len()
            || (!sp.velocity.is_empty() && sp.velocity.len() != limits.len())
            || sp
                .position
                .iter()
                .chain(&sp.velocity)
                .any(|v| !v.is_finite())
            || sp
                .position
                .iter()
                .zip(limits)
                .any(|(p, l)| *p < l.lower - 1e-9 || *p > l.upper + 1e-9);
        if bad {
            let mut v = self.violations.lock().expect("violations");
            if v.len() < 20 {
                v.push(format!("{context}: setpoint {sp:?} for limits {limits:?}"));
            }
        }
    }

    pub fn violations(&self) -> Vec<String> {
        self.violations.lock().expect("violations").clone()
    }

    pub fn checked(&self) -> u64 {
        self.checked.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// A remote robot double that checks every setpoint it receives (with
/// [`SetpointCheck`]) and reports its position (the last setpoint) every
/// `period`. Dropping it ends its link.
pub struct CheckingRobot {
    task: Option<tokio::task::JoinHandle<()>>,
    pub check: SetpointCheck,
}

impl CheckingRobot {
    /// Links as `robot` with `joints` over `channel`; `token` when auth is on.
    pub async fn link(
        channel: Channel,
        robot: &str,
        joints: &[&str],
        limits: Vec<Limits>,
        start: Vec<f64>,
        period: std::time::Duration,
        check: SetpointCheck,
    ) -> Self {
        use motion_proto::v1;
        let mut client = v1::robot_service_client::RobotServiceClient::new(channel);
        let (tx, rx) = tokio::sync::mpsc::channel(64);
        tx.send(v1::LinkRequest {
            msg: Some(v1::link_request::Msg::Hello(v1::LinkHello {
                robot: robot.into(),
                joints: joints.iter().map(|j| j.to_string()).collect(),
            })),
        })
        .await
        .expect("hello queued");
        let mut inbound = client
            .link(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .expect("link accepted")
            .into_inner();
        let first = inbound
            .message()
            .await
            .expect("accepted")
            .expect("accepted");
        assert!(matches!(
            first.msg,
            Some(v1::link_response::Msg::Accepted(_))
        ));
        let c = check.clone();
        let name = robot.to_owned();
        let task = tokio::spawn(async move {
            let mut position = start;
            let mut seq = 0u64;
            let mut every = tokio::time::interval(period);
            loop {
                tokio::select! {
                    _ = every.tick() => {
                        seq += 1;
                        let state = v1::LinkRequest {
                            msg: Some(v1::link_request::Msg::State(v1::JointState {
                                seq,
                                time_s: seq as f64 * period.as_secs_f64(),
                                position: position.clone(),
                                velocity: vec![],
                            })),
                        };
                        if tx.send(state).await.is_err() {
                            return;
                        }
                    }
                    msg = inbound.message() => match msg {
                        Ok(Some(v1::LinkResponse { msg: Some(v1::link_response::Msg::Setpoint(s)) })) => {
                            c.check(&s, &limits, &name);
                            if s.position.len() == position.len() && s.position.iter().all(|p| p.is_finite()) {
                                position = s.position;
                            }
                        }
                        Ok(Some(_)) => {}
                        _ => return,
                    },
                }
            }
        });
        Self {
            task: Some(task),
            check,
        }
    }
}

impl Drop for CheckingRobot {
    fn drop(&mut self) {
        if let Some(t) = self.task.take() {
            t.abort();
        }
    }
}

/// Puts `authorization: Bearer <token>` on every call of a typed client
/// (nothing when `None`).
#[derive(Debug, Clone, Default)]
pub struct Bearer(pub Option<String>);

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, Status> {
        if let Some(t) = &self.0 {
            let v = format!("Bearer {t}")
                .parse()
                .map_err(|_| Status::invalid_argument("token"))?;
            req.metadata_mut().insert("authorization", v);
        }
        Ok(req)
    }
}

/// A channel whose calls carry a [`Bearer`] token.
pub type Authed = tonic::service::interceptor::InterceptedService<Channel, Bearer>;

/// Reads back everything the daemon lists and checks each item is whole:
/// every demonstration's samples (as many as its listing says, each
/// finite), every pattern (its JSON parses), every robot, session,
/// group, token and the first audit page, and the fleet. `Err` names the
/// first listing or item that failed.
pub async fn check_listings(
    channel: Channel,
    token: Option<String>,
    auth: bool,
) -> Result<usize, String> {
    use motion_proto::v1;
    let b = Bearer(token);
    let ch = || tonic::service::interceptor::InterceptedService::new(channel.clone(), b.clone());
    let e = |what: &str| {
        let what = what.to_owned();
        move |s: Status| format!("{what}: {} {}", s.code(), s.message())
    };
    let mut items = 0;
    let mut dc = v1::demonstration_service_client::DemonstrationServiceClient::new(ch());
    let mut page = String::new();
    loop {
        let l = dc
            .list_demonstrations(v1::ListDemonstrationsRequest {
                page_size: 100,
                page_token: page.clone(),
                ..Default::default()
            })
            .await
            .map_err(e("ListDemonstrations"))?
            .into_inner();
        for info in &l.demonstrations {
            let mut s = dc
                .get_demonstration(v1::GetDemonstrationRequest {
                    name: info.name.clone(),
                    include_samples: true,
                    chunk_samples: 0,
                })
                .await
                .map_err(e(&format!("GetDemonstration {}", info.name)))?
                .into_inner();
            let (mut times, mut values) = (0u64, 0u64);
            while let Some(m) = s
                .message()
                .await
                .map_err(e(&format!("GetDemonstration {} stream", info.name)))?
            {
                if let Some(v1::get_demonstration_response::Part::Chunk(c)) = m.part {
                    if c.times.iter().chain(&c.values).any(|x| !x.is_finite()) {
                        return Err(format!(
                            "demonstration {} has a non-finite sample",
                            info.name
                        ));
                    }
                    times += c.times.len() as u64;
                    values += c.values.len() as u64;
                }
            }
            if times != info.samples || values != info.samples * info.dof_names.len() as u64 {
                return Err(format!(
                    "demonstration {} lists {} samples of {} DOFs, reads back {times} times and {values} values",
                    info.name,
                    info.samples,
                    info.dof_names.len()
                ));
            }
            items += 1;
        }
        if l.next_page_token.is_empty() {
            break;
        }
        page = l.next_page_token;
    }
    let mut pc = v1::pattern_service_client::PatternServiceClient::new(ch());
    let mut page = String::new();
    loop {
        let l = pc
            .list_patterns(v1::ListPatternsRequest {
                page_size: 100,
                page_token: page.clone(),
                ..Default::default()
            })
            .await
            .map_err(e("ListPatterns"))?
            .into_inner();
        for p in &l.patterns {
            let got = pc
                .get_pattern(v1::GetPatternRequest {
                    pattern: Some(v1::PatternRef {
                        library: p.library.clone(),
                        version: p.version,
                    }),
                })
                .await
                .map_err(e(&format!("GetPattern {}@{}", p.library, p.version)))?
                .into_inner();
            motion_policy::Pattern::from_json(&got.pattern_json)
                .map_err(|x| format!("pattern {}@{} does not parse: {x}", p.library, p.version))?;
            items += 1;
        }
        if l.next_page_token.is_empty() {
            break;
        }
        page = l.next_page_token;
    }
    let mut rc = v1::robot_service_client::RobotServiceClient::new(ch());
    let robots = rc
        .list_robots(v1::ListRobotsRequest {})
        .await
        .map_err(e("ListRobots"))?
        .into_inner()
        .robots;
    for r in &robots {
        rc.get_robot(v1::GetRobotRequest {
            name: r.name.clone(),
        })
        .await
        .map_err(e(&format!("GetRobot {}", r.name)))?;
        items += 1;
    }
    let mut sc = v1::session_service_client::SessionServiceClient::new(ch());
    let mut page = String::new();
    loop {
        let l = sc
            .list_sessions(v1::ListSessionsRequest {
                page_size: 100,
                page_token: page.clone(),
                ..Default::default()
            })
            .await
            .map_err(e("ListSessions"))?
            .into_inner();
        for s in &l.sessions {
            sc.get_session(v1::GetSessionRequest { id: s.id.clone() })
                .await
                .map_err(e(&format!("GetSession {}", s.id)))?;
            items += 1;
        }
        if l.next_page_token.is_empty() {
            break;
        }
        page = l.next_page_token;
    }
    v1::group_service_client::GroupServiceClient::new(ch())
        .list_groups(v1::ListGroupsRequest {})
        .await
        .map_err(e("ListGroups"))?;
    v1::fleet_service_client::FleetServiceClient::new(ch())
        .get_fleet(v1::GetFleetRequest {})
        .await
        .map_err(e("GetFleet"))?;
    if auth {
        items += v1::token_service_client::TokenServiceClient::new(ch())
            .list_tokens(v1::ListTokensRequest {
                include_inactive: true,
            })
            .await
            .map_err(e("ListTokens"))?
            .into_inner()
            .tokens
            .len();
        v1::audit_service_client::AuditServiceClient::new(ch())
            .list_audit(v1::ListAuditRequest::default())
            .await
            .map_err(e("ListAudit"))?;
    }
    Ok(items)
}

/// Whether the daemon answers its health check with SERVING.
pub async fn healthy(channel: Channel) -> bool {
    let mut hc = tonic_health::pb::health_client::HealthClient::new(channel);
    let r = tokio::time::timeout(
        std::time::Duration::from_secs(10),
        hc.check(tonic_health::pb::HealthCheckRequest::default()),
    )
    .await;
    matches!(r, Ok(Ok(h)) if h.get_ref().status
        == tonic_health::pb::health_check_response::ServingStatus::Serving as i32)
}
