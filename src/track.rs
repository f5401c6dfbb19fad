//! Kalman tracking of obstacles: fixed-capacity track table, gated association.
