//! Perception (no_std): from a frame of points to effective, boxed obstacles.
//!
//! The stages run in this order, each on buffers sized by the memory budget:
//!
//! | module | stage |
//! | --- | --- |
//! | [`pose`] | vehicle pose filter (speed, yaw rate, IMU, GNSS) |
//! | [`accumulate`] | scans placed with mount and pose into a bounded history (pushbroom, multi-layer, several lasers) |
//! | [`grid`] | region-of-interest crop and the vehicle-frame voxel grid |
//! | [`ground`] | road / ground segmentation |
//! | [`beams`] | the sensor's beam geometry (ring spacing, azimuth step) read from the frame |
//! | [`morph`] | top-view occupancy, depth-adaptive and traditional dilation/erosion |
//! | [`cluster`] | connected components and per-cluster statistics |
//! | [`features`] | oriented box model and the feature vector |
//! | [`detect`] | the detection pipeline that ties the stages together |
//! | [`camera`] | the camera path: registration, traversable colour model, camera evidence |

pub mod accumulate;
pub mod beams;
pub mod camera;
pub mod cluster;
pub mod detect;
pub mod features;
pub mod grid;
pub mod ground;
pub mod morph;
pub mod pose;
