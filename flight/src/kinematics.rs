//! IRB120 kinematics.
