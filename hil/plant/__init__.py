"""The emulated CRAFT: physics, its compiled kernel, the scripted hand, faults, the plant as a party on the bus."""
