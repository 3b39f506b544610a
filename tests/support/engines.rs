//! One database per test on either storage engine: a temporary SQLite
//! file, or a database in a throwaway PostgreSQL cluster
//! ([`motion_testkit::postgres::PgCluster`]: `initdb` as the `postgres`
//! user into a temp directory, a loopback port, stopped and removed on
//! drop). The scenarios of `tests/engines.rs` take a [`TestDb`] and run
//! once per engine.

use motion_server::storage::{Database, Engine, Storage};
use motion_testkit::postgres::PgCluster;

/// A test's database and what keeps it alive.
pub struct TestDb {
    database: Database,
    // Held for their Drop (the directory, or the cluster).
    _dir: Option<tempfile::TempDir>,
    _cluster: Option<PgCluster>,
}

impl TestDb {
    /// A fresh, empty database on `engine`. Panics (fails the test) when
    /// PostgreSQL is asked for and cannot be started.
    pub fn new(engine: Engine) -> Self {
        match engine {
            Engine::Sqlite => {
                let (dir, path) = super::temp_db();
                Self {
                    database: Database::Sqlite(path),
                    _dir: Some(dir),
                    _cluster: None,
                }
            }
            Engine::Postgres => {
                let cluster = PgCluster::start().expect("a throwaway PostgreSQL cluster");
                let url = cluster.create_database("motion").expect("createdb");
                Self {
                    database: url.parse().expect("the cluster's URL"),
                    _dir: None,
                    _cluster: Some(cluster),
                }
            }
        }
    }

    /// `--database` for a daemon on it.
    pub fn database(&self) -> Database {
        self.database.clone()
    }

    /// The defaults of `motiond` on this database.
    pub fn config(&self) -> motion_server::Config {
        motion_server::Config::with_database(self.database())
    }

    /// Opens the storage directly (as `motiond token create` does).
    pub async fn storage(&self) -> Storage {
        Storage::connect(&self.database, None)
            .await
            .expect("open the database")
    }

    /// Creates a token in the database, as `motiond token create` does;
    /// returns the token string.
    pub async fn create_token(&self, name: &str, role: &str, robots: &[&str]) -> String {
        let storage = self.storage().await;
        let tokens = motion_server::auth::Tokens::new(storage.clone());
        let role = motion_server::auth::Role::parse(role).expect("role");
        let robots: Vec<String> = robots.iter().map(|r| r.to_string()).collect();
        let (_, token) = tokens
            .create(name, role, &robots, None)
            .await
            .expect("token");
        storage.close().await;
        token
    }
}
