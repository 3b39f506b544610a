//! Every conversion between the wire types (`motion.v1`) and the domain
//! types, in one place. Wire → domain conversions validate (through
//! `validate.rs`) and answer INVALID_ARGUMENT naming the field; domain →
//! wire conversions cannot fail.

//!
//! | file | what |
//! |---|---|
//! | `pattern.rs` | demonstrations, fit options and reports, patterns, references |
//! | `session.rs` | session and group starts, modulations, stops, perturbations, session info, watch samples |
//! | `robot.rs` | robots, new robots, link setpoints, the fleet view |
//! | `access.rs` | tokens, audit entries, durations |

mod access;
mod pattern;
mod robot;
mod session;

pub use access::{NewTokenSpec, duration_s, new_token, token_spec};
pub use pattern::{fit_options, method_to_wire, parameters_json, pattern_sel};
pub use robot::{new_robot, setpoint_to_wire};
pub use session::{
    group_spec, modulation, params_to_wire, perturbation, replay_header, replay_item, start_spec,
    state_to_wire, stop_mode,
};
