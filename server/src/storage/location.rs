//! Where the database lives: a SQLite file or a PostgreSQL server.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The database `motiond` stores everything in (`--database`).
///
/// A `postgres://` or `postgresql://` URL means a PostgreSQL server
/// (`postgres://user:password@host:5432/motion`, every libpq-style
/// parameter sqlx understands, e.g. `?sslmode=require`); anything else is
/// the path of a SQLite file, the default (created if missing).
#[derive(Clone, PartialEq, Eq)]
pub enum Database {
    /// A SQLite file.
    Sqlite(PathBuf),
    /// A PostgreSQL server: the URL as given (it may hold a password:
    /// [`fmt::Display`] hides it).
    Postgres(String),
}

/// A `--database` value that names PostgreSQL but cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("`{url}` is not a usable PostgreSQL URL: {reason}")]
pub struct BadDatabaseUrl {
    /// The value, password hidden.
    pub url: String,
    /// What is wrong.
    pub reason: String,
}

impl Database {
    /// The SQLite file, if it is one.
    pub fn sqlite_path(&self) -> Option<&Path> {
        match self {
            Database::Sqlite(p) => Some(p),
            Database::Postgres(_) => None,
        }
    }

    /// Whether this is a PostgreSQL server.
    pub fn is_postgres(&self) -> bool {
        matches!(self, Database::Postgres(_))
    }
}

/// Whether `s` names PostgreSQL (its scheme, case-insensitively).
fn is_postgres_url(s: &str) -> bool {
    let lower = s.get(..13).unwrap_or(s).to_ascii_lowercase();
    lower.starts_with("postgres://") || lower.starts_with("postgresql://")
}

/// `url` with its password, if any, replaced by `***`.
fn redacted(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.into();
    };
    let authority_end = rest.find(['/', '?']).unwrap_or(rest.len());
    let (authority, tail) = rest.split_at(authority_end);
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}{tail}"),
            None => url.into(),
        },
        None => url.into(),
    }
}

impl FromStr for Database {
    type Err = BadDatabaseUrl;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if !is_postgres_url(s) {
            return Ok(Database::Sqlite(PathBuf::from(s)));
        }
        let bad = |reason: String| BadDatabaseUrl {
            url: redacted(s),
            reason,
        };
        // sqlx's own parser, so what passes here also connects the same way.
        sqlx::postgres::PgConnectOptions::from_str(s).map_err(|e| bad(e.to_string()))?;
        let rest = &s[s.find("://").map_or(0, |i| i + 3)..];
        let authority = &rest[..rest.find(['/', '?']).unwrap_or(rest.len())];
        let host = authority.rsplit_once('@').map_or(authority, |(_, h)| h);
        let has_socket = s.contains("host=");
        if host.is_empty() && !has_socket {
            return Err(bad(
                "no host (postgres://USER:PASSWORD@HOST:PORT/DATABASE, or ?host=/socket/dir)"
                    .into(),
            ));
        }
        Ok(Database::Postgres(s.to_owned()))
    }
}

impl From<PathBuf> for Database {
    fn from(p: PathBuf) -> Self {
        Database::Sqlite(p)
    }
}

impl From<&Path> for Database {
    fn from(p: &Path) -> Self {
        Database::Sqlite(p.to_path_buf())
    }
}

impl PartialEq<&Path> for Database {
    fn eq(&self, other: &&Path) -> bool {
        self.sqlite_path() == Some(*other)
    }
}

impl fmt::Display for Database {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Database::Sqlite(p) => write!(f, "{}", p.display()),
            Database::Postgres(url) => f.write_str(&redacted(url)),
        }
    }
}

impl fmt::Debug for Database {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Database::Sqlite(p) => f.debug_tuple("Sqlite").field(p).finish(),
            Database::Postgres(_) => f.debug_tuple("Postgres").field(&self.to_string()).finish(),
        }
    }
}

impl Serialize for Database {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Database::Sqlite(p) => p.serialize(s),
            Database::Postgres(url) => url.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Database {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_path_is_sqlite_and_a_url_postgres() {
        assert_eq!(
            "motiond.db".parse::<Database>().unwrap(),
            Database::Sqlite("motiond.db".into())
        );
        assert_eq!(
            "/var/lib/motion/m.db".parse::<Database>().unwrap(),
            Path::new("/var/lib/motion/m.db")
        );
        for url in [
            "postgres://motion@db.example:5432/motion",
            "PostgreSQL://u:p@127.0.0.1/m?sslmode=disable",
            "postgres:///motion?host=/run/postgresql",
        ] {
            let d: Database = url.parse().unwrap();
            assert!(d.is_postgres(), "{url}");
            assert_eq!(d.sqlite_path(), None);
        }
    }

    #[test]
    fn a_bad_postgres_url_is_refused_with_its_password_hidden() {
        let e = "postgres://u:secret@:notaport/m"
            .parse::<Database>()
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a usable PostgreSQL URL"), "{e}");
        assert!(!e.contains("secret") && e.contains("u:***@"), "{e}");
        let e = "postgres:///m".parse::<Database>().unwrap_err().to_string();
        assert!(e.contains("no host"), "{e}");
    }

    #[test]
    fn display_hides_the_password() {
        let d: Database = "postgres://motion:hunter2@db:5432/motion".parse().unwrap();
        assert_eq!(d.to_string(), "postgres://motion:***@db:5432/motion");
        assert!(!format!("{d:?}").contains("hunter2"));
    }
}
