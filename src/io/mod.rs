//! Drivers (std): serial ports, TCP, camera and CAN backends. No allocation after open.
