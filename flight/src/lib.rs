//! Flight side of PTWL: the control core, behaviours and safety supervisor.
//!
//! # Layout
//! - [`kinematics`]: IRB120 forward kinematics, Jacobian, closed-form IK.
