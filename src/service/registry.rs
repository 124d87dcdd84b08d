//! The fleet registry's lifecycle: registering a UAV (recorded in the database, then
//! its session task started), operator commands that change what a UAV flies and its
//! separation priority (recorded too), and restoring the whole registry when a server starts on an existing
//! database, so `GET /api/uavs` lists the fleet after a restart and a UAV that
//! reconnects flies its trajectory with its compensation mode and GP setting.
//!
//! A UAV that reconnects after a restart starts a **new flight**: an orderly stop ends
//! every flight (its end time is recorded), and the new server's clock is not the old
//! one's. The registry row names the UAV's newest flight (`last_flight_id`); a fail-over
//! that must continue the same flight starts from there.

use tokio::sync::oneshot;

use crate::store::{StoreError, UavRecord, UavRegistration};

use super::auth::StoredToken;
use super::clock::unix_ms;
use super::control::{Refusal, UavCommand};
use super::error::ApiError;
use super::session::{SessionCmd, SessionHandle, spawn_session};
use super::state::{AppState, refusal, token_refusal, valid_uav_id};
use crate::trajectory::Trajectory;

impl AppState {
    /// Registers a UAV with its token (or replaces the token of a registered one) and
    /// starts its session task, so a trajectory can be assigned before it connects.
    /// The registration is recorded in the database first: one the database refused
    /// is not made. Must be called inside a tokio runtime. Refused: an id outside
    /// [`super::state::UAV_ID_PATTERN`] (400), a token that is short, has spaces or control characters
    /// (400), or is the operator's or another UAV's (409). Two registrations racing
    /// with the same token for different UAVs can both pass the check; each token
    /// still opens only the UAV it identifies first.
    pub async fn register_uav(&self, uav_id: &str, token: &str) -> Result<(), ApiError> {
        self.register_uav_with(uav_id, token, None).await
    }

    /// [`Self::register_uav`] with a separation priority: `None` keeps a registered
    /// UAV's (0 for a new one).
    pub async fn register_uav_with(
        &self,
        uav_id: &str,
        token: &str,
        priority: Option<i32>,
    ) -> Result<(), ApiError> {
        self.register_batch(&[(uav_id, token)], priority).await
    }

    /// Registers many UAVs (`(id, token)` each) as [`Self::register_uav`] does one, in
    /// one database transaction: every one is checked first, and if any is refused, or
    /// the database refuses the batch, none is registered. A fleet brought up at once
    /// (the demo) waits for SQLite's write lock once, not once per UAV.
    pub async fn register_uavs(&self, uavs: &[(&str, &str)]) -> Result<(), ApiError> {
        self.register_batch(uavs, None).await
    }

    async fn register_batch(
        &self,
        uavs: &[(&str, &str)],
        priority: Option<i32>,
    ) -> Result<(), ApiError> {
        for (uav_id, _) in uavs {
            if !valid_uav_id(uav_id) {
                return Err(ApiError::BadRequest(format!(
                    "`{uav_id}`: UAV ids are 1-64 characters of [A-Za-z0-9_-] starting with a letter or digit"
                )));
            }
        }
        if self.shared.tasks.cancel.is_cancelled() {
            return Err(ApiError::Unavailable("the service is shutting down".into()));
        }
        {
            let tokens = self
                .shared
                .tokens
                .read()
                .map_err(|_| ApiError::Internal("token table poisoned".into()))?;
            for (i, (uav_id, token)) in uavs.iter().enumerate() {
                tokens.check_uav(uav_id, token).map_err(token_refusal)?;
                // Within the batch too: one token opens one UAV.
                if uavs[..i].iter().any(|(id, t)| t == token && id != uav_id) {
                    return Err(token_refusal(super::auth::TokenError::Duplicate));
                }
            }
        }
        let stored: Vec<StoredToken> = uavs.iter().map(|(_, t)| StoredToken::new(t)).collect();
        let rows: Vec<UavRegistration<'_>> = uavs
            .iter()
            .zip(&stored)
            .map(|((id, _), s)| (*id, &s.salt, &s.hash, priority))
            .collect();
        self.store().register_uavs(&rows, unix_ms()).await?;
        for ((uav_id, _), stored) in uavs.iter().zip(stored) {
            self.start_session(uav_id)?;
            self.set_token(uav_id, stored)?;
            if let (Some(p), Ok(separation)) = (priority, self.separation()) {
                separation.set_priority(uav_id, p);
            }
        }
        Ok(())
    }

    /// Sets a registered UAV's separation priority (recorded first: a change the
    /// database refused is not made). 404 if no such UAV is registered.
    pub async fn set_priority(&self, uav_id: &str, priority: i32) -> Result<(), ApiError> {
        let not_found = || ApiError::NotFound(format!("no UAV `{uav_id}` is registered"));
        self.handle(uav_id).ok_or_else(not_found)?;
        if !self.store().set_uav_priority(uav_id, priority).await? {
            return Err(not_found());
        }
        let separation = self
            .separation()
            .map_err(|e| ApiError::Internal(e.to_string()))?;
        separation.set_priority(uav_id, priority);
        Ok(())
    }

    /// Loads every UAV the database knows (with its token, trajectory, compensation
    /// mode and GP setting) and starts its session. Call once, right after building
    /// the state on an existing database; returns how many UAVs were restored.
    pub async fn restore_registry(&self) -> Result<usize, ApiError> {
        let records = self.store().registered_uavs().await?;
        for record in &records {
            self.restore(record).await?;
        }
        Ok(records.len())
    }

    async fn restore(&self, record: &UavRecord) -> Result<(), ApiError> {
        let handle = self.start_session(&record.id)?;
        self.set_token(
            &record.id,
            StoredToken {
                salt: record.token_salt,
                hash: record.token_hash,
            },
        )?;
        if let Ok(separation) = self.separation() {
            separation.set_priority(&record.id, record.priority);
        }
        if let Some(trajectory) = record.trajectory.clone() {
            self.hand_trajectory(&handle, trajectory, None).await?;
        }
        let mut commands = Vec::new();
        commands.extend(
            record
                .compensation
                .map(|mode| UavCommand::Compensation { mode }),
        );
        commands.extend(
            record
                .gp_learning
                .map(|enabled| UavCommand::GpLearning { enabled }),
        );
        for command in commands {
            // A setting this server cannot honour (e.g. GP learning on a server without
            // a learner) is reported and skipped: the UAV still flies.
            if let Err(e) = self.hand_command(&handle, command.clone()).await {
                tracing::warn!(uav = %record.id, ?command, error = %e, "a stored UAV setting was not restored");
            }
        }
        Ok(())
    }

    /// Applies an operator command to a UAV's session; a GP-learning or compensation
    /// change it accepted is recorded in the registry.
    pub async fn command_uav(&self, uav_id: &str, command: UavCommand) -> Result<(), ApiError> {
        let handle = self
            .handle(uav_id)
            .ok_or_else(|| ApiError::NotFound(format!("no UAV `{uav_id}` is registered")))?;
        if let UavCommand::Hover { override_conflicts } = command {
            return self
                .hover(uav_id, &handle, command, override_conflicts)
                .await;
        }
        self.hand_command(&handle, command.clone()).await?;
        let recorded: Result<(), StoreError> = match command {
            UavCommand::GpLearning { enabled } => {
                self.store().set_uav_gp_learning(uav_id, enabled).await
            }
            UavCommand::Compensation { mode } => {
                self.store().set_uav_compensation(uav_id, mode).await
            }
            UavCommand::Hover { .. } | UavCommand::Land {} | UavCommand::Resume {} => Ok(()),
        };
        Ok(recorded?)
    }

    /// The hover command, checked as an assignment: a stationary path at the UAV's
    /// state now against every other UAV's trajectory, one at a time with the other
    /// assignments (the session publishes the hover before this returns). A UAV with
    /// no state yet is not checked: its session cannot hover (422) or, for sessions
    /// that can, stays where it is.
    async fn hover(
        &self,
        uav_id: &str,
        handle: &SessionHandle,
        command: UavCommand,
        override_conflicts: bool,
    ) -> Result<(), ApiError> {
        let separation = self
            .separation()
            .map_err(|e| ApiError::Internal(e.to_string()))?;
        let _one_at_a_time = self.shared.assigning.lock().await;
        let state = handle.published.borrow().status.state;
        let mut conflicts = Vec::new();
        if let Some(s) = state {
            let hover = Trajectory::Hover {
                x_m: s[0],
                y_m: s[1],
            };
            let now = self.clock().now_nanos();
            conflicts = separation
                .check_assignment(
                    uav_id,
                    &hover,
                    &self.fleet_handles(),
                    now,
                    override_conflicts,
                )
                .map_err(|e| {
                    refusal(
                        e,
                        "; send {\"command\": \"hover\", \"override\": true} to accept it",
                    )
                })?;
        }
        self.hand_command(handle, command).await?;
        separation.forget_hold(uav_id);
        if !conflicts.is_empty() {
            let record = SessionCmd::Record {
                at_nanos: self.clock().now_nanos(),
                kind: "separation_override".into(),
                detail: serde_json::json!({ "conflicts": conflicts }),
            };
            handle
                .tx
                .send(record)
                .await
                .map_err(|_| ApiError::Unavailable("the UAV's session has stopped".into()))?;
        }
        Ok(())
    }

    async fn hand_command(
        &self,
        handle: &SessionHandle,
        command: UavCommand,
    ) -> Result<(), ApiError> {
        let stopped = || ApiError::Unavailable("the UAV's session has stopped".into());
        let (done, wait) = oneshot::channel();
        handle
            .tx
            .send(SessionCmd::Command { command, done })
            .await
            .map_err(|_| stopped())?;
        wait.await
            .map_err(|_| stopped())?
            .map_err(ApiError::Unprocessable)
    }

    /// The UAV's session handle, starting its task if it has none.
    fn start_session(&self, uav_id: &str) -> Result<SessionHandle, ApiError> {
        let shared = &self.shared;
        let mut fleet = shared
            .fleet
            .write()
            .map_err(|_| ApiError::Internal("fleet registry poisoned".into()))?;
        if let Some(handle) = fleet.get(uav_id) {
            return Ok(handle.clone());
        }
        let session = shared
            .factory
            .create(uav_id, shared.tasks.clock.now_nanos())
            .map_err(|e| {
                ApiError::Internal(format!("could not start the session of `{uav_id}`: {e}"))
            })?;
        let failed = shared
            .factory
            .error_text(Refusal::SessionFailed, "the control session failed");
        let handle = spawn_session(
            &shared.tasks,
            &shared.tracker,
            uav_id.to_owned(),
            session,
            failed,
        );
        fleet.insert(uav_id.to_owned(), handle.clone());
        Ok(handle)
    }

    fn set_token(&self, uav_id: &str, stored: StoredToken) -> Result<(), ApiError> {
        self.shared
            .tokens
            .write()
            .map_err(|_| ApiError::Internal("token table poisoned".into()))?
            .set_uav_stored(uav_id, stored);
        Ok(())
    }
}
