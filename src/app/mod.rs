//! Runtime (std): threads, queues, scheduling, deadline monitor, configuration.

pub mod queue;
