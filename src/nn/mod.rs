//! The back-propagation network: int8-quantized inference without allocation.
