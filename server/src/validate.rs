//! Boundary checks shared by the handlers.

use crate::error::{ServiceError, ServiceResult};

/// Names of demonstrations and library entries: 1–128 characters of
/// `[A-Za-z0-9._-]`, not starting with `.` or `-`.
pub fn name(field: &str, value: &str) -> ServiceResult<()> {
    let ok = !value.is_empty()
        && value.len() <= 128
        && value
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
        && !value.starts_with(['.', '-']);
    if ok {
        Ok(())
    } else {
        Err(ServiceError::invalid(
            field,
            format!(
                "`{value}` is not a valid name (1-128 characters of A-Z a-z 0-9 . _ -, not starting with . or -)"
            ),
        ))
    }
}

/// A short free-form label (DOF name, unit, tag): 1–64 printable characters.
pub fn label(field: &str, value: &str) -> ServiceResult<()> {
    if value.is_empty() || value.len() > 64 || value.chars().any(|c| c.is_control() || c == ',') {
        return Err(ServiceError::invalid(
            field,
            format!("`{value}` must be 1-64 printable characters without commas"),
        ));
    }
    Ok(())
}

/// Page size with a default and a cap.
pub fn page_size(requested: u32) -> u32 {
    match requested {
        0 => 50,
        n => n.min(1000),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert!(name("n", "gait-1.v2_x").is_ok());
        for bad in ["", ".x", "-x", "a b", "a/b", &"x".repeat(129)] {
            assert!(name("n", bad).is_err(), "{bad}");
        }
    }
}
