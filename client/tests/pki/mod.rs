//! Test certificates made at test time with rcgen: a CA, a server
//! certificate for 127.0.0.1 and localhost signed by it, a client
//! certificate signed by it, and an unrelated CA; all written as PEM files
//! into a directory (the daemon reads files, as `motiond --tls-cert` does).

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The files (and the PEM text of what a fake server takes in memory).
pub(crate) struct Pki {
    pub(crate) ca: PathBuf,
    pub(crate) other_ca: PathBuf,
    pub(crate) server_cert_file: PathBuf,
    pub(crate) server_key_file: PathBuf,
    pub(crate) server_cert: String,
    pub(crate) server_key: String,
    pub(crate) ca_pem: String,
    pub(crate) client_cert: PathBuf,
    pub(crate) client_key: PathBuf,
}

impl Pki {
    pub(crate) fn new(dir: &Path) -> Self {
        use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
        let ca_params = |name: &str| {
            let mut p = CertificateParams::new(Vec::<String>::new()).expect("params");
            p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
            p.distinguished_name.push(DnType::CommonName, name);
            p
        };
        let ca_key = KeyPair::generate().expect("key");
        let ca_cert = ca_params("motion test CA")
            .self_signed(&ca_key)
            .expect("ca");
        let issuer = Issuer::new(ca_params("motion test CA"), ca_key);
        let other_key = KeyPair::generate().expect("key");
        let other = ca_params("another CA").self_signed(&other_key).expect("ca");

        let server_key = KeyPair::generate().expect("key");
        let server = CertificateParams::new(vec!["127.0.0.1".to_owned(), "localhost".to_owned()])
            .expect("params")
            .signed_by(&server_key, &issuer)
            .expect("server cert");
        let client_key = KeyPair::generate().expect("key");
        let mut client_params = CertificateParams::new(Vec::<String>::new()).expect("params");
        client_params
            .distinguished_name
            .push(DnType::CommonName, "robot arm");
        let client = client_params
            .signed_by(&client_key, &issuer)
            .expect("client cert");

        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).expect("write pem");
            p
        };
        Self {
            ca: write("ca.pem", &ca_cert.pem()),
            other_ca: write("other-ca.pem", &other.pem()),
            server_cert_file: write("server.pem", &server.pem()),
            server_key_file: write("server.key", &server_key.serialize_pem()),
            server_cert: server.pem(),
            server_key: server_key.serialize_pem(),
            ca_pem: ca_cert.pem(),
            client_cert: write("client.pem", &client.pem()),
            client_key: write("client.key", &client_key.serialize_pem()),
        }
    }
}
