//! The pattern library as the services see it: one resolver from a
//! pattern reference (`name`, `name@version`, latest) to a stored pattern,
//! with one NOT_FOUND wording, used by get, delete, export and session
//! start.

use crate::error::{ServiceError, ServiceResult};
use crate::storage::{PatternRecord, Storage};

/// A pattern reference: a library entry and a version (`None` = latest).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PatternSel {
    /// Library entry name (validated).
    pub library: String,
    /// Version, from 1; `None` for the latest.
    pub version: Option<u32>,
}

impl std::fmt::Display for PatternSel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.version {
            Some(v) => write!(f, "{}@{v}", self.library),
            None => f.write_str(&self.library),
        }
    }
}

impl PatternSel {
    /// NOT_FOUND for this reference.
    pub fn not_found(&self) -> ServiceError {
        ServiceError::NotFound {
            kind: "pattern",
            name: self.to_string(),
        }
    }
}

/// The stored pattern `sel` names.
pub async fn resolve(storage: &Storage, sel: &PatternSel) -> ServiceResult<PatternRecord> {
    storage
        .get_pattern(&sel.library, sel.version)
        .await?
        .ok_or_else(|| sel.not_found())
}

/// Deletes what `sel` names (every version with `all`); returns how many
/// versions went. NOT_FOUND when nothing matched.
pub async fn delete(storage: &Storage, sel: &PatternSel, all: bool) -> ServiceResult<u32> {
    let n = storage
        .delete_pattern(&sel.library, sel.version, all)
        .await?;
    if n == 0 {
        let sel = if all {
            PatternSel {
                version: None,
                ..sel.clone()
            }
        } else {
            sel.clone()
        };
        return Err(sel.not_found());
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn references_read_like_the_cli_writes_them() {
        let latest = PatternSel {
            library: "walk".into(),
            version: None,
        };
        assert_eq!(latest.to_string(), "walk");
        let v2 = PatternSel {
            version: Some(2),
            ..latest
        };
        assert_eq!(v2.not_found().to_string(), "pattern `walk@2` not found");
    }
}
