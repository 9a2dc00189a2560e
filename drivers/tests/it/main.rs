//! The single integration-test binary of mocap-drivers: codec vectors, the captured session, link faults, the driver and the emulator.

mod alloc;
mod capture;
mod cyberglove;
mod driver;
mod emulator;
mod faults;
mod fivedt;
mod garbage;
mod opengloves;
mod pty;
mod transport;
mod util;
mod vectors;
