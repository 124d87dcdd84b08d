//! Model predictive control (not written yet).
