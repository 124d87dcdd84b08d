//! Model-discrepancy workflow (not written yet).
