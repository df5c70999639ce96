//! dcspose-config: the daemon configuration. Placeholder until the daemon issue fills it.
