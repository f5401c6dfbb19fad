//! Road / ground segmentation without an assumed sensor height or a flat world.
