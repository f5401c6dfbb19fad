//! Runtime (std): threads, queues, scheduling, deadline monitor, configuration.
