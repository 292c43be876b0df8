//! roadfuse calibration: the radar's spatial and temporal θ from radar–LiDAR pairs (work in progress).
