//! dcspose-hal: camera and GPIO traits and backends. Placeholder until the daemon issue fills it.
