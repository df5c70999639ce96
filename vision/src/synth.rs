//! Placeholder: scene composition for synthesis, filled by the foundation issue.
