//! dcspose-bridge: the Modbus/TCP server (being written).

fn main() {}
