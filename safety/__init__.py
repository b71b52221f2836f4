"""Human-cable collision safety: detection, identification, classification,
management and post-collision, as pure functions over arrays plus one state
machine. Nothing here knows about CAN or Rerun."""
