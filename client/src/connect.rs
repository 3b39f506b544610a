//! Connection options and the channel to `motiond`, shared by `motionctl`
//! and `motion-robot`.
//!
//! Each option has a flag and an environment variable; a flag wins over
//! its variable (see [`ConnectArgs::resolve`]). The server address may be
//! `host:port` (taken as `http://host:port`, or `https://host:port` when a
//! TLS option is given), `http://host:port` or `https://host:port`. TLS
//! uses rustls: with `--ca-cert FILE` only that CA is trusted (a private
//! deployment), otherwise the system's root certificates; `--client-cert`
//! and `--client-key` present a client certificate (mutual TLS). A token
//! is sent as `authorization: Bearer <token>` on every call by
//! [`Bearer`], a tonic interceptor.
//!
//! Errors say what is wrong in one line: a bad address is never reported
//! as an unreachable server, and "is it running?" is asked only when the
//! connection was refused.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::time::Duration;

use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};

/// The daemon's address when neither `--server` nor `MOTION_SERVER` is
/// given: the default of `motiond --listen`.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:50051";

/// How long a connection attempt (TCP and TLS handshake) may take before
/// it counts as unreachable: 5 s.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// Environment variable of `--server`.
pub const ENV_SERVER: &str = "MOTION_SERVER";
/// Environment variable of `--token`.
pub const ENV_TOKEN: &str = "MOTION_TOKEN";
/// Environment variable of `--ca-cert`.
pub const ENV_CA_CERT: &str = "MOTION_CA_CERT";
/// Environment variable of `--client-cert`.
pub const ENV_CLIENT_CERT: &str = "MOTION_CLIENT_CERT";
/// Environment variable of `--client-key`.
pub const ENV_CLIENT_KEY: &str = "MOTION_CLIENT_KEY";

/// How to reach `motiond`. Every field is optional here: unset fields
/// come from the environment, then from the defaults, in
/// [`ConnectArgs::resolve`].
#[derive(Debug, Clone, Default, clap::Args)]
#[command(next_help_heading = "Connection")]
pub struct ConnectArgs {
    /// The daemon's address: `host:port` (plain HTTP/2, or TLS when a TLS
    /// option is given), `http://host:port`, or `https://host:port` for
    /// TLS [env: MOTION_SERVER] [default: http://127.0.0.1:50051]
    #[arg(long, value_name = "URL")]
    pub server: Option<String>,
    /// API token, sent as `authorization: Bearer <TOKEN>` on every call
    /// [env: MOTION_TOKEN]
    #[arg(long, value_name = "TOKEN")]
    pub token: Option<String>,
    /// PEM file of the CA that signed the server's certificate: trusted
    /// instead of the system's roots (implies TLS) [env: MOTION_CA_CERT]
    #[arg(long, value_name = "FILE")]
    pub ca_cert: Option<PathBuf>,
    /// PEM client certificate for mutual TLS, with `--client-key`
    /// [env: MOTION_CLIENT_CERT]
    #[arg(long, value_name = "FILE")]
    pub client_cert: Option<PathBuf>,
    /// PEM private key of `--client-cert` [env: MOTION_CLIENT_KEY]
    #[arg(long, value_name = "FILE")]
    pub client_key: Option<PathBuf>,
}

/// Why a connection could not be set up or made.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    /// The address is not one the client understands.
    #[error(
        "--server `{url}` is not a server address: {reason} (expected host:port, http://host:port or https://host:port)"
    )]
    BadUrl {
        /// The address as given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// TLS options with an explicit `http://` address.
    #[error(
        "TLS was asked for with {flags}, but `{url}` is plain http: use https:// (or host:port)"
    )]
    TlsNeedsHttps {
        /// The address as given.
        url: String,
        /// The TLS flags that were given.
        flags: String,
    },
    /// Only one of `--client-cert` and `--client-key`.
    #[error("--client-cert and --client-key go together: {missing} is missing")]
    HalfIdentity {
        /// The flag that is missing.
        missing: &'static str,
    },
    /// A certificate or key file cannot be read.
    #[error("{flag} {}: cannot read: {source}", path.display())]
    Read {
        /// The flag that named the file.
        flag: &'static str,
        /// The file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// The token cannot be sent in an HTTP header.
    #[error("the token is not usable in an HTTP header (visible ASCII characters only)")]
    BadToken,
    /// The TLS settings were refused before connecting.
    #[error("TLS settings for {url}: {detail}")]
    TlsConfig {
        /// The normalised address.
        url: String,
        /// What the TLS library said.
        detail: String,
    },
    /// The TLS handshake failed.
    #[error("TLS handshake with {url} failed: {detail}{hint}")]
    Tls {
        /// The normalised address.
        url: String,
        /// What went wrong, from the error chain.
        detail: String,
        /// A suggestion, or empty.
        hint: &'static str,
    },
    /// Nothing answered, or the connection was refused.
    #[error("cannot reach motiond at {url}: {detail}{hint}")]
    Unreachable {
        /// The normalised address.
        url: String,
        /// What went wrong, from the error chain.
        detail: String,
        /// A suggestion, or empty.
        hint: &'static str,
    },
}

impl ConnectArgs {
    /// Field by field, `self` where set, else `fallback` (e.g. a verb's
    /// own `--server` over one given before the verb).
    pub fn or(&self, fallback: &ConnectArgs) -> ConnectArgs {
        ConnectArgs {
            server: self.server.clone().or_else(|| fallback.server.clone()),
            token: self.token.clone().or_else(|| fallback.token.clone()),
            ca_cert: self.ca_cert.clone().or_else(|| fallback.ca_cert.clone()),
            client_cert: self
                .client_cert
                .clone()
                .or_else(|| fallback.client_cert.clone()),
            client_key: self
                .client_key
                .clone()
                .or_else(|| fallback.client_key.clone()),
        }
    }

    /// The flags that are set, as typed (`--server`, ...), for messages.
    pub fn given(&self) -> Vec<&'static str> {
        [
            ("--server", self.server.is_some()),
            ("--token", self.token.is_some()),
            ("--ca-cert", self.ca_cert.is_some()),
            ("--client-cert", self.client_cert.is_some()),
            ("--client-key", self.client_key.is_some()),
        ]
        .into_iter()
        .filter_map(|(f, set)| set.then_some(f))
        .collect()
    }

    /// Fills unset fields from the process environment (`MOTION_SERVER`,
    /// `MOTION_TOKEN`, `MOTION_CA_CERT`, `MOTION_CLIENT_CERT`,
    /// `MOTION_CLIENT_KEY`; an empty variable counts as unset), reads the
    /// certificate files and checks the combination.
    pub fn resolve(&self) -> Result<Target, ConnectError> {
        self.resolve_with(|k| std::env::var(k).ok())
    }

    /// [`ConnectArgs::resolve`] with the environment given as a lookup.
    pub fn resolve_with(
        &self,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<Target, ConnectError> {
        let var = |k: &str| env(k).filter(|v| !v.is_empty());
        let path = |p: &Option<PathBuf>, k: &str| p.clone().or_else(|| var(k).map(PathBuf::from));
        let server = self
            .server
            .clone()
            .or_else(|| var(ENV_SERVER))
            .unwrap_or_else(|| DEFAULT_SERVER.to_owned());
        let token = self.token.clone().or_else(|| var(ENV_TOKEN));
        let ca_cert = path(&self.ca_cert, ENV_CA_CERT);
        let client_cert = path(&self.client_cert, ENV_CLIENT_CERT);
        let client_key = path(&self.client_key, ENV_CLIENT_KEY);

        let mut tls_flags = Vec::new();
        if ca_cert.is_some() {
            tls_flags.push("--ca-cert");
        }
        if client_cert.is_some() || client_key.is_some() {
            tls_flags.push("--client-cert/--client-key");
        }
        let url = normalise_url(&server, !tls_flags.is_empty())?;
        let https = url.starts_with("https://");
        if !https && !tls_flags.is_empty() {
            return Err(ConnectError::TlsNeedsHttps {
                url: server,
                flags: tls_flags.join(" and "),
            });
        }
        let tls = if https {
            let mut config = ClientTlsConfig::new();
            match &ca_cert {
                Some(p) => {
                    config = config.ca_certificate(Certificate::from_pem(read(p, "--ca-cert")?))
                }
                None => config = config.with_native_roots(),
            }
            match (&client_cert, &client_key) {
                (Some(c), Some(k)) => {
                    config = config.identity(Identity::from_pem(
                        read(c, "--client-cert")?,
                        read(k, "--client-key")?,
                    ));
                }
                (Some(_), None) => {
                    return Err(ConnectError::HalfIdentity {
                        missing: "--client-key",
                    });
                }
                (None, Some(_)) => {
                    return Err(ConnectError::HalfIdentity {
                        missing: "--client-cert",
                    });
                }
                (None, None) => {}
            }
            Some(config)
        } else {
            None
        };
        let bearer = match &token {
            Some(t) => Bearer::new(t)?,
            None => Bearer::default(),
        };
        Ok(Target {
            url,
            tls,
            bearer,
            client_cert: client_cert.is_some(),
        })
    }
}

fn read(path: &Path, flag: &'static str) -> Result<Vec<u8>, ConnectError> {
    std::fs::read(path).map_err(|source| ConnectError::Read {
        flag,
        path: path.to_path_buf(),
        source,
    })
}

/// `host:port` → `http://host:port` (`https://` when `tls`); an explicit
/// `http://` or `https://` stays. Refuses other schemes, paths, and
/// addresses without a host.
pub fn normalise_url(given: &str, tls: bool) -> Result<String, ConnectError> {
    let bad = |reason: &str| ConnectError::BadUrl {
        url: given.to_owned(),
        reason: reason.to_owned(),
    };
    let s = given.trim();
    if s.is_empty() {
        return Err(bad("it is empty"));
    }
    let full = match s.split_once("://") {
        Some((scheme, _)) if scheme == "http" || scheme == "https" => s.to_owned(),
        Some((scheme, _)) => {
            return Err(bad(&format!(
                "scheme `{scheme}` is not supported (http or https)"
            )));
        }
        None if tls => format!("https://{s}"),
        None => format!("http://{s}"),
    };
    let uri: http::Uri = full
        .parse()
        .map_err(|e: http::uri::InvalidUri| bad(&e.to_string()))?;
    let Some(authority) = uri.authority() else {
        return Err(bad("no host"));
    };
    if authority.host().is_empty() {
        return Err(bad("no host"));
    }
    if authority.port().is_none() {
        return Err(bad("no port (motiond listens on 50051 by default)"));
    }
    if !matches!(uri.path(), "" | "/") {
        return Err(bad("a gRPC server address has no path"));
    }
    Ok(format!(
        "{}://{}",
        uri.scheme_str().unwrap_or("http"),
        authority
    ))
}

/// Resolved connection options, ready to connect.
#[derive(Debug, Clone)]
pub struct Target {
    url: String,
    tls: Option<ClientTlsConfig>,
    bearer: Bearer,
    client_cert: bool,
}

impl Target {
    /// The normalised address (`http://host:port` or `https://host:port`).
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Whether a token will be sent.
    pub fn has_token(&self) -> bool {
        self.bearer.0.is_some()
    }

    /// Connects (TCP, and the TLS handshake for https), within
    /// [`CONNECT_TIMEOUT`]. `keepalive`: send HTTP/2 pings this often and
    /// drop the connection when one is not answered within the same time
    /// (a link that dies silently is noticed); `None` sends none.
    pub async fn connect(&self, keepalive: Option<Duration>) -> Result<Connection, ConnectError> {
        let mut endpoint =
            Endpoint::from_shared(self.url.clone()).map_err(|e| ConnectError::BadUrl {
                url: self.url.clone(),
                reason: chain(&e),
            })?;
        endpoint = endpoint.connect_timeout(CONNECT_TIMEOUT);
        if let Some(every) = keepalive {
            endpoint = endpoint
                .http2_keep_alive_interval(every)
                .keep_alive_timeout(every)
                .keep_alive_while_idle(true);
        }
        if let Some(tls) = &self.tls {
            endpoint = endpoint
                .tls_config(tls.clone())
                .map_err(|e| ConnectError::TlsConfig {
                    url: self.url.clone(),
                    detail: chain(&e),
                })?;
        }
        let channel = endpoint.connect().await.map_err(|e| self.classify(&e))?;
        Ok(Connection {
            channel,
            target: self.clone(),
        })
    }

    fn classify(&self, e: &(dyn StdError + 'static)) -> ConnectError {
        let detail = chain(e);
        if let Some(hint) = tls_hint(&detail, self.client_cert) {
            return ConnectError::Tls {
                url: self.url.clone(),
                detail,
                hint,
            };
        }
        let hint = match io_kind(e) {
            Some(std::io::ErrorKind::ConnectionRefused) => " (is it running?)",
            Some(std::io::ErrorKind::TimedOut) => {
                " (nothing answered within 5 s: check the address)"
            }
            _ if detail.contains("timed out") => {
                " (nothing answered within 5 s: check the address)"
            }
            _ if detail.contains("lookup") || detail.contains("resolve") => " (unknown host name)",
            _ => "",
        };
        ConnectError::Unreachable {
            url: self.url.clone(),
            detail,
            hint,
        }
    }

    /// One line for a refused or failed call: `Code: message`, then what
    /// the transport said (a TLS alert, a reset) and, where the cause is
    /// clear, what to do (give a token, a client certificate).
    pub fn explain(&self, s: &tonic::Status) -> String {
        let mut line = format!("{:?}: {}", s.code(), s.message());
        if let Some(src) = StdError::source(s) {
            let detail = chain(src);
            if !detail.is_empty() && !s.message().contains(&detail) {
                line.push_str(": ");
                line.push_str(&detail);
            }
        }
        let hint = match s.code() {
            tonic::Code::Unauthenticated if !self.has_token() => {
                " (no token was sent: give one with --token or MOTION_TOKEN)"
            }
            tonic::Code::Unauthenticated => " (the token was refused)",
            _ => match tls_hint(&line, self.client_cert) {
                Some(h) => h,
                // A server that requires client certificates closes a TLS
                // 1.3 connection without one after the handshake: the
                // client sees its first call fail on a closed connection.
                None if self.url.starts_with("https://") && !self.client_cert && dropped(&line) => {
                    " (the server closed the TLS connection: if it requires a client certificate, give --client-cert and --client-key)"
                }
                None => "",
            },
        };
        line.push_str(hint);
        line
    }
}

/// Whether a refusal is final: the caller is not authenticated or not
/// allowed. Retrying the same call cannot succeed.
pub fn is_refusal(s: &tonic::Status) -> bool {
    matches!(
        s.code(),
        tonic::Code::Unauthenticated | tonic::Code::PermissionDenied
    )
}

/// A connected channel with the token interceptor.
#[derive(Debug, Clone)]
pub struct Connection {
    channel: Channel,
    target: Target,
}

/// The transport every client of this crate uses: the channel with
/// [`Bearer`] in front.
pub type Service = InterceptedService<Channel, Bearer>;

impl Connection {
    /// A service to build any generated client on, e.g.
    /// `SessionServiceClient::new(conn.service())`.
    pub fn service(&self) -> Service {
        InterceptedService::new(self.channel.clone(), self.target.bearer.clone())
    }

    /// The options this connection was made with.
    pub fn target(&self) -> &Target {
        &self.target
    }
}

/// The interceptor that adds `authorization: Bearer <token>` to every
/// request (nothing without a token). The value is marked sensitive, so it
/// is never printed by the HTTP stack's debug output.
#[derive(Debug, Clone, Default)]
pub struct Bearer(Option<MetadataValue<Ascii>>);

impl Bearer {
    /// The header value for `token`; refuses characters HTTP headers cannot
    /// carry.
    pub fn new(token: &str) -> Result<Self, ConnectError> {
        let token = token.trim();
        if token.is_empty() || !token.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(ConnectError::BadToken);
        }
        let mut v: MetadataValue<Ascii> = format!("Bearer {token}")
            .parse()
            .map_err(|_| ConnectError::BadToken)?;
        v.set_sensitive(true);
        Ok(Self(Some(v)))
    }
}

impl Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// The messages of an error chain, joined by `: `, without the layers that
/// only repeat what they wrap ("tcp connect error: tcp connect error") or
/// say nothing ("transport error").
pub fn chain(e: &(dyn StdError + 'static)) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut cur: Option<&(dyn StdError + 'static)> = Some(e);
    while let Some(err) = cur {
        let msg = err.to_string();
        let msg = msg.trim();
        let generic = matches!(msg, "transport error" | "" | "client error (Connect)");
        let repeated = parts.iter().any(|p| p.contains(msg));
        if !generic && !repeated {
            // A layer that printed its cause inline makes the cause's
            // own entry redundant; drop what the new message repeats.
            parts.retain(|p| !msg.contains(p.as_str()));
            parts.push(msg.to_owned());
        }
        cur = err.source();
    }
    parts.join(": ")
}

fn io_kind(e: &(dyn StdError + 'static)) -> Option<std::io::ErrorKind> {
    let mut cur: Option<&(dyn StdError + 'static)> = Some(e);
    while let Some(err) = cur {
        if let Some(io) = err.downcast_ref::<std::io::Error>()
            && io.kind() != std::io::ErrorKind::Other
        {
            return Some(io.kind());
        }
        cur = err.source();
    }
    None
}

/// Whether a failure reads as a connection closed under the call.
fn dropped(detail: &str) -> bool {
    let d = detail.to_ascii_lowercase();
    [
        "broken pipe",
        "connection reset",
        "stream closed",
        "connection closed",
        "eof",
    ]
    .iter()
    .any(|w| d.contains(w))
}

/// A suggestion when the error is a TLS failure; `None` when it is not.
fn tls_hint(detail: &str, client_cert: bool) -> Option<&'static str> {
    let d = detail.to_ascii_lowercase();
    if d.contains("causedasendentity") {
        Some(
            " (the server's certificate is a CA certificate: make it with basicConstraints CA:FALSE, e.g. `openssl req -x509 ... -addext basicConstraints=critical,CA:FALSE`)",
        )
    } else if d.contains("unknownissuer") || d.contains("unknown issuer") {
        Some(
            " (the server's certificate is not signed by a trusted CA: give its CA with --ca-cert)",
        )
    } else if d.contains("notvalidforname") || d.contains("not valid for name") {
        Some(" (the server's certificate is not for this host name)")
    } else if d.contains("certificaterequired") || d.contains("certificate required") {
        Some(if client_cert {
            " (the server refused the client certificate)"
        } else {
            " (the server wants a client certificate: --client-cert and --client-key)"
        })
    } else if d.contains("badcertificate")
        || d.contains("unknownca")
        || d.contains("bad certificate")
        || d.contains("decrypterror")
    {
        Some(" (the server refused the client certificate)")
    } else if d.contains("corrupt message") || d.contains("invalidcontenttype") {
        Some(" (the server does not speak TLS: for a plain server use http:// or host:port)")
    } else if d.contains("invalid peer certificate") || d.contains("tls") || d.contains("handshake")
    {
        Some("")
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_port_is_taken_as_http_and_schemes_are_kept() {
        assert_eq!(
            normalise_url("127.0.0.1:50051", false).expect("ok"),
            "http://127.0.0.1:50051"
        );
        assert_eq!(
            normalise_url("localhost:7000", true).expect("ok"),
            "https://localhost:7000"
        );
        assert_eq!(
            normalise_url("https://h:1/", false).expect("ok"),
            "https://h:1"
        );
        for (bad, why) in [
            ("", "empty"),
            ("ftp://h:1", "scheme `ftp`"),
            ("http://h", "no port"),
            ("h:1/x", "no path"),
            ("http://:1", "host"),
        ] {
            let e = normalise_url(bad, false).expect_err(bad).to_string();
            assert!(e.contains(why), "{bad}: {e}");
            assert!(!e.contains("running"), "{e}");
        }
    }

    #[test]
    fn flags_win_over_the_environment_and_tls_needs_https() {
        let env = |k: &str| match k {
            ENV_SERVER => Some("10.0.0.1:9".to_owned()),
            ENV_TOKEN => Some("from-env".to_owned()),
            _ => None,
        };
        let t = ConnectArgs::default().resolve_with(env).expect("ok");
        assert_eq!(t.url(), "http://10.0.0.1:9");
        assert!(t.has_token());
        let given = ConnectArgs {
            server: Some("h:2".into()),
            ..ConnectArgs::default()
        };
        assert_eq!(given.resolve_with(env).expect("ok").url(), "http://h:2");
        assert_eq!(
            ConnectArgs::default()
                .resolve_with(|_| None)
                .expect("ok")
                .url(),
            DEFAULT_SERVER
        );
        let e = ConnectArgs {
            server: Some("http://h:2".into()),
            ca_cert: Some("/nonexistent/ca.pem".into()),
            ..ConnectArgs::default()
        }
        .resolve_with(|_| None)
        .expect_err("http with a CA");
        assert!(matches!(e, ConnectError::TlsNeedsHttps { .. }), "{e}");
        let e = ConnectArgs {
            server: Some("h:2".into()),
            ca_cert: Some("/nonexistent/ca.pem".into()),
            ..ConnectArgs::default()
        }
        .resolve_with(|_| None)
        .expect_err("unreadable CA");
        assert!(
            e.to_string().contains("--ca-cert /nonexistent/ca.pem"),
            "{e}"
        );
        let e = ConnectArgs {
            server: Some("https://h:2".into()),
            client_key: Some("/k.pem".into()),
            ..ConnectArgs::default()
        }
        .resolve_with(|_| None)
        .expect_err("half identity");
        assert!(e.to_string().contains("--client-cert is missing"), "{e}");
    }

    #[test]
    fn the_interceptor_adds_the_bearer_header_only_with_a_token() {
        let mut b = Bearer::new("s3cret").expect("token");
        let req = b.call(tonic::Request::new(())).expect("ok");
        assert_eq!(
            req.metadata()
                .get("authorization")
                .and_then(|v| v.to_str().ok()),
            Some("Bearer s3cret")
        );
        let req = Bearer::default().call(tonic::Request::new(())).expect("ok");
        assert!(req.metadata().get("authorization").is_none());
        assert!(Bearer::new("two words").is_err());
        assert!(Bearer::new("").is_err());
    }

    #[test]
    fn tls_failures_say_what_to_change() {
        let hint = |d: &str| tls_hint(d, false).unwrap_or("none");
        assert!(
            hint("invalid peer certificate: Other(OtherError(CaUsedAsEndEntity))")
                .contains("CA:FALSE")
        );
        assert!(hint("invalid peer certificate: UnknownIssuer").contains("--ca-cert"));
        assert!(hint("received fatal alert: CertificateRequired").contains("--client-cert"));
        assert_eq!(hint("connection refused"), "none");
    }

    #[test]
    fn an_error_chain_says_each_thing_once() {
        #[derive(Debug)]
        struct E(&'static str, Option<Box<E>>);
        impl std::fmt::Display for E {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.0)
            }
        }
        impl StdError for E {
            fn source(&self) -> Option<&(dyn StdError + 'static)> {
                self.1.as_deref().map(|e| e as _)
            }
        }
        let e = E(
            "transport error",
            Some(Box::new(E(
                "tcp connect error",
                Some(Box::new(E(
                    "tcp connect error",
                    Some(Box::new(E("Connection refused (os error 111)", None))),
                ))),
            ))),
        );
        assert_eq!(
            chain(&e),
            "tcp connect error: Connection refused (os error 111)"
        );
    }
}
