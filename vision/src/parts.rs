//! Placeholder: filled by the foundation issue (see docs/).
