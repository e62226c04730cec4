//! Flight side of PTWL: the control core, behaviours and safety supervisor,
//! and the drivers that connect them to the arm and the F/T sensor.
//!
//! # Layout
//! - [`kinematics`]: IRB120 forward kinematics, Jacobian, closed-form IK.
//! - [`egm`]: ABB Externally Guided Motion wire codec.
//! - [`netft`]: ATI Net F/T RDT wire codec.

pub mod egm;
pub mod kinematics;
pub mod netft;
