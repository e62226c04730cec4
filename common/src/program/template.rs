//! Turning a state's command template into the concrete command it runs,
//! by multiplying its scaled parameters by captured values.

use crate::command::{BehaviourCommand, Command, CommandError};

use super::model::{CommandTemplate, ScalableParam};

/// Why a template could not become a command to issue.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SubstituteError {
    /// The capture has not been recorded in this run.
    #[error("capture `{0}` has no value yet")]
    Unset(String),
    /// A parameter was scaled on a command that is not a PTWL.
    #[error("`{0}` scales a parameter of a command that has none (only ptwl x..rz can be scaled)")]
    NotScalable(String),
    /// The substituted command is out of range.
    #[error("{0}")]
    Invalid(#[from] CommandError),
}

impl CommandTemplate {
    /// A template with nothing scaled: the command as it is.
    pub fn fixed(command: Command) -> Self {
        Self {
            command,
            scaled: Vec::new(),
        }
    }

    /// The command with every scaled parameter multiplied by its capture's
    /// value (`value_of` answers for a name), validated: what may be issued.
    pub fn substitute(
        &self,
        value_of: impl Fn(&str) -> Option<f64>,
    ) -> Result<Command, SubstituteError> {
        let mut command = self.command.clone();
        for s in &self.scaled {
            let v =
                value_of(&s.capture).ok_or_else(|| SubstituteError::Unset(s.capture.clone()))?;
            let Command::Behaviour(BehaviourCommand::Ptwl(p)) = &mut command else {
                return Err(SubstituteError::NotScalable(s.capture.clone()));
            };
            let i = s.param as usize;
            match s.param {
                ScalableParam::X | ScalableParam::Y | ScalableParam::Z => p.translation_m[i] *= v,
                _ => p.rotation_rad[i - 3] *= v,
            }
        }
        command.validate()?;
        Ok(command)
    }

    /// The distinct capture names the template uses, in order of use.
    pub fn captures_used(&self) -> Vec<&str> {
        let mut names: Vec<&str> = Vec::new();
        for s in &self.scaled {
            if !names.contains(&s.capture.as_str()) {
                names.push(&s.capture);
            }
        }
        names
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::command::PtwlParams;
    use crate::program::model::Scaled;

    fn slide() -> CommandTemplate {
        let p = PtwlParams::new(Vector3::new(0.02, 0.005, 0.0), Vector3::new(0.0, 0.0, 0.05));
        CommandTemplate {
            command: Command::Behaviour(BehaviourCommand::Ptwl(p)),
            scaled: vec![
                Scaled {
                    param: ScalableParam::X,
                    capture: "dir".into(),
                },
                Scaled {
                    param: ScalableParam::Rz,
                    capture: "dir".into(),
                },
            ],
        }
    }

    #[test]
    fn a_negative_capture_flips_the_scaled_components_only() {
        let cmd = slide().substitute(|_| Some(-1.0)).unwrap();
        let Command::Behaviour(BehaviourCommand::Ptwl(p)) = cmd else {
            panic!()
        };
        assert_eq!(p.translation_m, Vector3::new(-0.02, 0.005, 0.0));
        assert_eq!(p.rotation_rad, Vector3::new(0.0, 0.0, -0.05));
    }

    #[test]
    fn an_unset_capture_or_an_out_of_range_result_gives_no_command() {
        assert_eq!(
            slide().substitute(|_| None),
            Err(SubstituteError::Unset("dir".into()))
        );
        let e = slide().substitute(|_| Some(100.0)).unwrap_err();
        assert!(
            matches!(&e, SubstituteError::Invalid(c) if c.field == "ptwl.translation_m"),
            "{e}"
        );
    }

    #[test]
    fn captures_used_are_listed_once() {
        assert_eq!(slide().captures_used(), vec!["dir"]);
    }
}
