//! Connected components of the occupancy image and per-cluster point statistics.
