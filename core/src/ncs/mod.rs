//! Networked control: clock sync, delay compensators, Session and UavClient (not written yet).
