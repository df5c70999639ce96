//! Placeholder: the crop-and-normalise rule, filled by the extractor issue.
