//! Top-view occupancy image and depth-adaptive / traditional dilation and erosion.
