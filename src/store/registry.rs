//! The UAV registry's rows: who is registered (with the salted hash of the token),
//! what each UAV was assigned (trajectory, compensation mode, GP learning), its
//! separation priority and its newest flight, so a restarted server knows its fleet.
//! The service writes here on registration, on assignments, commands and priority
//! changes (the log writer names a UAV's newest flight when it writes the flight's
//! row); it reads everything once at start.

use serde::{Deserialize, Serialize};

use crate::ncs::CompensationMode;
use crate::trajectory::Trajectory;

use super::db::Store;
use super::error::StoreError;

/// One registered UAV as the registry keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UavRecord {
    /// The UAV id.
    pub id: String,
    /// The salt of its token.
    pub token_salt: [u8; 16],
    /// SHA-256 of the salt followed by the token.
    pub token_hash: [u8; 32],
    /// When it was first registered, Unix ms.
    pub registered_at_unix_ms: i64,
    /// The trajectory assigned last; `None`: none was.
    pub trajectory: Option<Trajectory>,
    /// The compensation mode chosen last; `None`: the server's default.
    pub compensation: Option<CompensationMode>,
    /// GP learning on/off as last commanded; `None`: the server's default.
    pub gp_learning: Option<bool>,
    /// Name of the model its session last flew.
    pub model: Option<String>,
    /// Its newest flight.
    pub last_flight_id: Option<i64>,
    /// Its separation priority (the lower one of a conflicting pair yields); 0 unless
    /// set.
    pub priority: i32,
}

/// One UAV to register: id, token salt, token hash, priority (`None`: keep a
/// registered UAV's, 0 for a new one).
pub type UavRegistration<'a> = (&'a str, &'a [u8; 16], &'a [u8; 32], Option<i32>);

#[derive(Debug, sqlx::FromRow)]
struct UavRow {
    id: String,
    token_salt: Vec<u8>,
    token_hash: Vec<u8>,
    registered_at_unix_ms: i64,
    trajectory: Option<String>,
    compensation: Option<String>,
    gp_learning: Option<bool>,
    model: Option<String>,
    last_flight_id: Option<i64>,
    priority: i32,
}

fn json_column<T: serde::de::DeserializeOwned>(
    column: &'static str,
    text: Option<&str>,
) -> Result<Option<T>, StoreError> {
    text.map(|t| {
        serde_json::from_str(t).map_err(|source| StoreError::CorruptJson { column, source })
    })
    .transpose()
}

fn to_json<T: Serialize>(column: &'static str, value: &T) -> Result<String, StoreError> {
    serde_json::to_string(value).map_err(|source| StoreError::CorruptJson { column, source })
}

impl TryFrom<UavRow> for UavRecord {
    type Error = StoreError;
    fn try_from(r: UavRow) -> Result<Self, StoreError> {
        let bad_len = |column: &'static str| StoreError::CorruptBlob { column };
        Ok(UavRecord {
            token_salt: r
                .token_salt
                .as_slice()
                .try_into()
                .map_err(|_| bad_len("token_salt"))?,
            token_hash: r
                .token_hash
                .as_slice()
                .try_into()
                .map_err(|_| bad_len("token_hash"))?,
            trajectory: json_column("trajectory", r.trajectory.as_deref())?,
            compensation: json_column("compensation", r.compensation.as_deref())?,
            id: r.id,
            registered_at_unix_ms: r.registered_at_unix_ms,
            gp_learning: r.gp_learning,
            model: r.model,
            last_flight_id: r.last_flight_id,
            priority: r.priority,
        })
    }
}

impl Store {
    /// Registers a UAV, or replaces the token of a registered one (its assignments,
    /// priority and flights stay).
    pub async fn register_uav(
        &self,
        id: &str,
        token_salt: &[u8; 16],
        token_hash: &[u8; 32],
        registered_at_unix_ms: i64,
    ) -> Result<(), StoreError> {
        self.register_uavs(&[(id, token_salt, token_hash, None)], registered_at_unix_ms)
            .await
    }

    /// Registers many UAVs (`(id, token salt, token hash, priority)` each) in one
    /// transaction: all or none, and one wait for SQLite's write lock instead of one
    /// per UAV (a fleet registered one statement at a time queues each statement
    /// behind the flight log's writer). A priority of `None` keeps a registered UAV's
    /// (0 for a new one).
    pub async fn register_uavs(
        &self,
        uavs: &[UavRegistration<'_>],
        registered_at_unix_ms: i64,
    ) -> Result<(), StoreError> {
        let mut tx = self.pool().begin().await?;
        for (id, token_salt, token_hash, priority) in uavs {
            sqlx::query(
                "INSERT INTO uavs (id, token_salt, token_hash, registered_at_unix_ms, priority)
                 VALUES (?1, ?2, ?3, ?4, COALESCE(?5, 0))
                 ON CONFLICT (id) DO UPDATE SET token_salt = ?2, token_hash = ?3,
                     priority = COALESCE(?5, priority)",
            )
            .bind(id)
            .bind(token_salt.as_slice())
            .bind(token_hash.as_slice())
            .bind(registered_at_unix_ms)
            .bind(priority)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Records a UAV's separation priority; `false` if no such UAV is registered.
    pub async fn set_uav_priority(&self, id: &str, priority: i32) -> Result<bool, StoreError> {
        let done = sqlx::query("UPDATE uavs SET priority = ?1 WHERE id = ?2")
            .bind(priority)
            .bind(id)
            .execute(self.pool())
            .await?;
        Ok(done.rows_affected() > 0)
    }

    /// Every registered UAV, by id.
    pub async fn registered_uavs(&self) -> Result<Vec<UavRecord>, StoreError> {
        let rows: Vec<UavRow> = sqlx::query_as(
            "SELECT id, token_salt, token_hash, registered_at_unix_ms, trajectory,
                    compensation, gp_learning, model, last_flight_id, priority
             FROM uavs ORDER BY id",
        )
        .fetch_all(self.pool())
        .await?;
        rows.into_iter().map(UavRecord::try_from).collect()
    }

    /// Records the trajectory assigned to a UAV.
    pub async fn set_uav_trajectory(
        &self,
        id: &str,
        trajectory: &Trajectory,
    ) -> Result<(), StoreError> {
        self.set_uav_trajectories(&[(id, trajectory)]).await
    }

    /// Records the trajectories assigned to many UAVs in one transaction (all or
    /// none; one wait for the write lock the flight log keeps busy).
    pub async fn set_uav_trajectories(
        &self,
        assigned: &[(&str, &Trajectory)],
    ) -> Result<(), StoreError> {
        let mut tx = self.pool().begin().await?;
        for (id, trajectory) in assigned {
            sqlx::query("UPDATE uavs SET trajectory = ?1 WHERE id = ?2")
                .bind(to_json("trajectory", trajectory)?)
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Records the compensation mode chosen for a UAV.
    pub async fn set_uav_compensation(
        &self,
        id: &str,
        mode: CompensationMode,
    ) -> Result<(), StoreError> {
        sqlx::query("UPDATE uavs SET compensation = ?1 WHERE id = ?2")
            .bind(to_json("compensation", &mode)?)
            .bind(id)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// Records whether GP learning is on for a UAV.
    pub async fn set_uav_gp_learning(&self, id: &str, enabled: bool) -> Result<(), StoreError> {
        sqlx::query("UPDATE uavs SET gp_learning = ?1 WHERE id = ?2")
            .bind(enabled)
            .bind(id)
            .execute(self.pool())
            .await?;
        Ok(())
    }
}
