"""cdpr-hil runtime: configuration, robot model, control, plant, loop, telemetry, CLI."""
