"""The simulation loop: clock, sensor scheduler, ground truth."""
