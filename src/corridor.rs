//! Driving corridor from vehicle speed and yaw rate, brake request and steering corridor.
