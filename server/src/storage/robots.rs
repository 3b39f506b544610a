//! Stored robots (the built-in simulated robot is configured, not stored).

use sqlx::Row;

use super::{Result, Storage, StorageError, now_ms};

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
        let r = sqlx::query(
            "INSERT INTO robots (name, backend, urdf, joints, created_ms) VALUES (?, ?, ?, ?, ?)
             ON CONFLICT(name) DO NOTHING",
        )
        .bind(name)
        .bind(backend.as_str())
        .bind(urdf)
        .bind(joints_json)
        .bind(created_ms)
        .execute(self.pool())
        .await?;
        Ok((r.rows_affected() > 0).then(|| RobotRecord {
            name: name.into(),
            backend,
            urdf: urdf.map(str::to_owned),
            joints: joints.to_vec(),
            created_ms,
        }))
    }

    /// One robot.
    pub async fn get_robot(&self, name: &str) -> Result<Option<RobotRecord>> {
        let row = sqlx::query(
            "SELECT name, backend, urdf, joints, created_ms FROM robots WHERE name = ?",
        )
        .bind(name)
        .fetch_optional(self.pool())
        .await?;
        row.as_ref().map(robot_record).transpose()
    }

    /// Every stored robot, by name.
    pub async fn list_robots(&self) -> Result<Vec<RobotRecord>> {
        let rows =
            sqlx::query("SELECT name, backend, urdf, joints, created_ms FROM robots ORDER BY name")
                .fetch_all(self.pool())
                .await?;
        rows.iter().map(robot_record).collect()
    }

    /// Deletes a robot; false when it did not exist.
    pub async fn delete_robot(&self, name: &str) -> Result<bool> {
        let r = sqlx::query("DELETE FROM robots WHERE name = ?")
            .bind(name)
            .execute(self.pool())
            .await?;
        Ok(r.rows_affected() > 0)
    }
}

fn robot_record(r: &sqlx::sqlite::SqliteRow) -> Result<RobotRecord> {
    let backend = match r.try_get::<String, _>("backend")?.as_str() {
        "simulated" => RobotBackend::Simulated,
        "remote" => RobotBackend::Remote,
        other => return Err(StorageError::Corrupt(format!("robot backend `{other}`"))),
    };
    let joints: String = r.try_get("joints")?;
    Ok(RobotRecord {
        name: r.try_get("name")?,
        backend,
        urdf: r.try_get("urdf")?,
        joints: serde_json::from_str(&joints)
            .map_err(|e| StorageError::Corrupt(format!("robot joints: {e}")))?,
        created_ms: r.try_get("created_ms")?,
    })
}
