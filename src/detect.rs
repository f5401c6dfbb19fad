//! The detection pipeline: ROI crop → voxel grid → ground → morphology → clusters →
//! effective-obstacle fusion → box model and features.
