//! The built-in simulated robot `sim`: a kinematic humanoid with 29 joints
//! (ideal tracking of the safe setpoints, joints can be blocked). It stands
//! in until the rapier humanoid of issue 4 lands.

use motion_engine::JointLimits;

/// Name of the built-in robot.
pub const SIM_ROBOT: &str = "sim";

/// Joint names and limits of `sim`: legs (hip ×3, knee, ankle ×2 per side),
/// waist ×3, arms (shoulder ×3, elbow, wrist ×3 per side). Radians, rad/s.
pub fn sim_joints() -> Vec<JointLimits> {
    let mut out = Vec::with_capacity(29);
    let mut add = |name: String, lower: f64, upper: f64| {
        out.push(JointLimits {
            name,
            lower,
            upper,
            max_velocity: 10.0,
        });
    };
    for side in ["l", "r"] {
        add(format!("{side}_hip_pitch"), -2.0, 1.5);
        add(format!("{side}_hip_roll"), -0.8, 0.8);
        add(format!("{side}_hip_yaw"), -0.8, 0.8);
        add(format!("{side}_knee"), -0.1, 2.4);
        add(format!("{side}_ankle_pitch"), -0.9, 0.7);
        add(format!("{side}_ankle_roll"), -0.5, 0.5);
    }
    for axis in ["yaw", "roll", "pitch"] {
        add(format!("waist_{axis}"), -1.0, 1.0);
    }
    for side in ["l", "r"] {
        add(format!("{side}_shoulder_pitch"), -3.0, 3.0);
        add(format!("{side}_shoulder_roll"), -1.5, 3.0);
        add(format!("{side}_shoulder_yaw"), -2.5, 2.5);
        add(format!("{side}_elbow"), -0.1, 2.6);
        add(format!("{side}_wrist_yaw"), -1.5, 1.5);
        add(format!("{side}_wrist_pitch"), -1.2, 1.2);
        add(format!("{side}_wrist_roll"), -1.5, 1.5);
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn twenty_nine_distinct_joints() {
        let j = super::sim_joints();
        assert_eq!(j.len(), 29);
        let mut names: Vec<&str> = j.iter().map(|x| x.name.as_str()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), 29);
        assert!(
            j.iter()
                .all(|x| x.lower < 0.0 + x.upper && x.lower <= 0.0 && x.upper >= 0.0)
        );
    }
}
