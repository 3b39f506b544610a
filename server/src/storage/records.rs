//! Session recordings (migration 0005): the replay header and the ticks in
//! chunks of little-endian blobs ([`RecordChunk::encode`]). Numbers in the
//! header are stored as their `f64` bits, so a replay starts from exactly
//! the values the session started from.

use motion_engine::{JointLimits, RecordChunk};
use motion_policy::EffectiveParams;
use serde_json::{Value, json};

use super::{Result, Storage, StorageError, with_pool};

/// What rebuilds a recorded session's policy, configuration and pose (the
/// pattern is the session row's library and version, the tick rate its
/// `tick_hz`).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordHeader {
    /// Each member's phase offset, cycles.
    pub offsets: Vec<f64>,
    /// The parameters in force at the first tick.
    pub targets: EffectiveParams,
    /// Every backend joint, in backend order.
    pub joints: Vec<JointLimits>,
    /// Pattern DOF → backend joint.
    pub mapping: Vec<usize>,
    /// Soft-start blend, s.
    pub soft_start_s: f64,
    /// Watchdog, s.
    pub watchdog_s: f64,
    /// The pose read before the first tick, rad per backend joint.
    pub pose: Vec<f64>,
}

/// A recording as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordInfo {
    /// The replay header.
    pub header: RecordHeader,
    /// Ticks stored.
    pub ticks: u64,
    /// Ticks the RT thread could not record (the recording ends before them).
    pub lost_ticks: u64,
    /// The session ended and every chunk is stored.
    pub finished: bool,
}

fn bits(v: f64) -> Value {
    json!(v.to_bits())
}

fn bits_list(vs: &[f64]) -> Value {
    Value::Array(vs.iter().map(|&v| bits(v)).collect())
}

impl RecordHeader {
    fn to_json(&self) -> String {
        let t = &self.targets;
        json!({
            "offsets": bits_list(&self.offsets),
            "targets": {
                "e0": bits(t.e0), "k": bits(t.k), "alpha_u": bits(t.alpha_u),
                "alpha_y": bits(t.alpha_y), "midpoint": bits_list(&t.midpoint),
            },
            "joints": self.joints.iter().map(|j| json!({
                "name": j.name, "lower": bits(j.lower), "upper": bits(j.upper),
                "max_velocity": bits(j.max_velocity),
            })).collect::<Vec<_>>(),
            "mapping": self.mapping,
            "soft_start_s": bits(self.soft_start_s),
            "watchdog_s": bits(self.watchdog_s),
            "pose": bits_list(&self.pose),
        })
        .to_string()
    }

    fn from_json(s: &str) -> Result<Self> {
        let bad = |what: &str| StorageError::Corrupt(format!("recording header: {what}"));
        let v: Value = serde_json::from_str(s).map_err(|e| bad(&e.to_string()))?;
        let f = |v: &Value, key: &str| {
            v.get(key)
                .and_then(Value::as_u64)
                .map(f64::from_bits)
                .ok_or_else(|| bad(key))
        };
        let list = |v: &Value, key: &str| -> Result<Vec<f64>> {
            v.get(key)
                .and_then(Value::as_array)
                .ok_or_else(|| bad(key))?
                .iter()
                .map(|x| x.as_u64().map(f64::from_bits).ok_or_else(|| bad(key)))
                .collect()
        };
        let t = v.get("targets").ok_or_else(|| bad("targets"))?;
        let joints = v
            .get("joints")
            .and_then(Value::as_array)
            .ok_or_else(|| bad("joints"))?
            .iter()
            .map(|j| {
                Ok(JointLimits {
                    name: j
                        .get("name")
                        .and_then(Value::as_str)
                        .ok_or_else(|| bad("joint name"))?
                        .to_owned(),
                    lower: f(j, "lower")?,
                    upper: f(j, "upper")?,
                    max_velocity: f(j, "max_velocity")?,
                })
            })
            .collect::<Result<_>>()?;
        let mapping = v
            .get("mapping")
            .and_then(Value::as_array)
            .ok_or_else(|| bad("mapping"))?
            .iter()
            .map(|x| x.as_u64().map(|j| j as usize).ok_or_else(|| bad("mapping")))
            .collect::<Result<_>>()?;
        Ok(Self {
            offsets: list(&v, "offsets")?,
            targets: EffectiveParams {
                e0: f(t, "e0")?,
                k: f(t, "k")?,
                midpoint: list(t, "midpoint")?,
                alpha_u: f(t, "alpha_u")?,
                alpha_y: f(t, "alpha_y")?,
            },
            joints,
            mapping,
            soft_start_s: f(&v, "soft_start_s")?,
            watchdog_s: f(&v, "watchdog_s")?,
            pose: list(&v, "pose")?,
        })
    }
}

/// A recording's row as stored.
#[derive(sqlx::FromRow)]
struct RecordRow {
    header: String,
    ticks: i64,
    lost_ticks: i64,
    finished: i64,
}

impl Storage {
    /// Starts the recording of session row `session` with its header.
    pub async fn insert_record(&self, session: i64, header: &RecordHeader) -> Result<()> {
        with_pool!(self, pool => {
            sqlx::query(
                "INSERT INTO session_records (session_id, header, joints) VALUES ($1, $2, $3)",
            )
            .bind(session)
            .bind(header.to_json())
            .bind(header.joints.len() as i64)
            .execute(pool)
            .await?;
        });
        Ok(())
    }

    /// Appends chunk number `seq` of a recording (and counts its ticks), in
    /// one transaction.
    pub async fn insert_record_chunk(
        &self,
        session: i64,
        seq: u64,
        chunk: &RecordChunk,
    ) -> Result<()> {
        let data = chunk.encode();
        with_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            sqlx::query(
                "INSERT INTO session_record_chunks (session_id, seq, first_tick, ticks, data) VALUES ($1, $2, $3, $4, $5)",
            )
            .bind(session)
            .bind(seq as i64)
            .bind(chunk.ticks.first().copied().unwrap_or(0) as i64)
            .bind(chunk.len() as i64)
            .bind(&data)
            .execute(&mut *tx)
            .await?;
            sqlx::query("UPDATE session_records SET ticks = ticks + $1 WHERE session_id = $2")
                .bind(chunk.len() as i64)
                .bind(session)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
        });
        Ok(())
    }

    /// Marks a recording finished, with the ticks it lost.
    pub async fn finish_record(&self, session: i64, lost_ticks: u64) -> Result<()> {
        with_pool!(self, pool => {
            sqlx::query(
                "UPDATE session_records SET finished = 1, lost_ticks = $1 WHERE session_id = $2",
            )
            .bind(lost_ticks as i64)
            .bind(session)
            .execute(pool)
            .await?;
        });
        Ok(())
    }

    /// A session's recording (`None`: not recorded).
    pub async fn get_record(&self, session: i64) -> Result<Option<RecordInfo>> {
        let row: Option<RecordRow> = with_pool!(self, pool => {
            sqlx::query_as(
                "SELECT header, ticks, lost_ticks, finished FROM session_records WHERE session_id = $1",
            )
            .bind(session)
            .fetch_optional(pool)
            .await?
        });
        row.map(|r| {
            Ok(RecordInfo {
                header: RecordHeader::from_json(&r.header)?,
                ticks: r.ticks as u64,
                lost_ticks: r.lost_ticks as u64,
                finished: r.finished != 0,
            })
        })
        .transpose()
    }

    /// Chunk number `seq` of a recording (`None` past the last).
    pub async fn get_record_chunk(&self, session: i64, seq: u64) -> Result<Option<RecordChunk>> {
        let data: Option<Vec<u8>> = with_pool!(self, pool => {
            sqlx::query_scalar(
                "SELECT data FROM session_record_chunks WHERE session_id = $1 AND seq = $2",
            )
            .bind(session)
            .bind(seq as i64)
            .fetch_optional(pool)
            .await?
        });
        data.map(|d| {
            RecordChunk::decode(&d)
                .map_err(|e| StorageError::Corrupt(format!("recording of session {session}: {e}")))
        })
        .transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_reads_back_bit_for_bit() {
        let h = RecordHeader {
            offsets: vec![0.0, 0.25],
            targets: EffectiveParams {
                e0: 0.1 + 0.2,
                k: std::f64::consts::TAU,
                midpoint: vec![-0.0, 1e-300],
                alpha_u: 200.0,
                alpha_y: 50.0,
            },
            joints: vec![JointLimits {
                name: "l_knee".into(),
                lower: -2.1,
                upper: 0.0,
                max_velocity: 10.0,
            }],
            mapping: vec![0],
            soft_start_s: 1.0,
            watchdog_s: 0.1,
            pose: vec![-0.3],
        };
        let back = RecordHeader::from_json(&h.to_json()).expect("reads");
        assert_eq!(back.to_json(), h.to_json());
        assert_eq!(back.targets.midpoint[0].to_bits(), (-0.0f64).to_bits());
        assert!(RecordHeader::from_json("{}").is_err());
    }
}
