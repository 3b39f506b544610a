//! Stored robots (the built-in simulated robot is configured, not stored).

use super::{Result, Storage, StorageError, now_ms, with_pool};

/// Where a stored robot's setpoints go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotBackend {
    /// A rapier humanoid built from the stored URDF.
    Simulated,
    /// A robot connecting over `RobotService.Link`.
    Remote,
}

impl RobotBackend {
    fn as_str(self) -> &'static str {
        match self {
            Self::Simulated => "simulated",
            Self::Remote => "remote",
        }
    }
}

/// One joint as stored (radians, rad/s, N·m).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StoredJoint {
    /// Name.
    pub name: String,
    /// Lower limit, rad.
    pub lower: f64,
    /// Upper limit, rad.
    pub upper: f64,
    /// Velocity limit, rad/s.
    pub max_velocity: f64,
    /// Effort limit, N·m (0 = not given).
    pub max_effort: f64,
}

/// A stored robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotRecord {
    /// Unique name.
    pub name: String,
    /// Backend.
    pub backend: RobotBackend,
    /// URDF document, when given.
    pub urdf: Option<String>,
    /// Joints, in the backend's order.
    pub joints: Vec<StoredJoint>,
    /// Creation time, ms since the Unix epoch.
    pub created_ms: i64,
}

/// A robot row.
#[derive(sqlx::FromRow)]
struct RobotRow {
    name: String,
    backend: String,
    urdf: Option<String>,
    joints: String,
    created_ms: i64,
}

impl Storage {
    /// Stores a validated robot; `None` when the name is taken.
    pub async fn insert_robot(
        &self,
        name: &str,
        backend: RobotBackend,
        urdf: Option<&str>,
        joints: &[StoredJoint],
    ) -> Result<Option<RobotRecord>> {
        let created_ms = now_ms();
        let joints_json = serde_json::to_string(joints)
            .map_err(|e| StorageError::Corrupt(format!("robot joints: {e}")))?;
        let n = with_pool!(self, pool => {
            sqlx::query(
                "INSERT INTO robots (name, backend, urdf, joints, created_ms) VALUES ($1, $2, $3, $4, $5)
                 ON CONFLICT(name) DO NOTHING",
            )
            .bind(name)
            .bind(backend.as_str())
            .bind(urdf)
            .bind(&joints_json)
            .bind(created_ms)
            .execute(pool)
            .await?
            .rows_affected()
        });
        Ok((n > 0).then(|| RobotRecord {
            name: name.into(),
            backend,
            urdf: urdf.map(str::to_owned),
            joints: joints.to_vec(),
            created_ms,
        }))
    }

    /// One robot.
    pub async fn get_robot(&self, name: &str) -> Result<Option<RobotRecord>> {
        let row: Option<RobotRow> = with_pool!(self, pool => {
            sqlx::query_as("SELECT name, backend, urdf, joints, created_ms FROM robots WHERE name = $1")
                .bind(name)
                .fetch_optional(pool)
                .await?
        });
        row.map(robot_record).transpose()
    }

    /// Every stored robot, by name.
    pub async fn list_robots(&self) -> Result<Vec<RobotRecord>> {
        let rows: Vec<RobotRow> = with_pool!(self, pool => {
            sqlx::query_as("SELECT name, backend, urdf, joints, created_ms FROM robots ORDER BY name")
                .fetch_all(pool)
                .await?
        });
        rows.into_iter().map(robot_record).collect()
    }

    /// Deletes a robot; false when it did not exist.
    pub async fn delete_robot(&self, name: &str) -> Result<bool> {
        let n = with_pool!(self, pool => {
            sqlx::query("DELETE FROM robots WHERE name = $1")
                .bind(name)
                .execute(pool)
                .await?
                .rows_affected()
        });
        Ok(n > 0)
    }
}

fn robot_record(r: RobotRow) -> Result<RobotRecord> {
    let backend = match r.backend.as_str() {
        "simulated" => RobotBackend::Simulated,
        "remote" => RobotBackend::Remote,
        other => return Err(StorageError::Corrupt(format!("robot backend `{other}`"))),
    };
    Ok(RobotRecord {
        name: r.name,
        backend,
        urdf: r.urdf,
        joints: serde_json::from_str(&r.joints)
            .map_err(|e| StorageError::Corrupt(format!("robot joints: {e}")))?,
        created_ms: r.created_ms,
    })
}
