"""The runtime that runs on the rig: pose, model, trajectory, tensions, joint control, supervisor, loop, clocks."""
