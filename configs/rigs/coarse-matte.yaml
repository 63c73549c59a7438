# A rig that scans in 1 deg steps (360 readings a turn, the last repeating the first: 361),
# in front of matter surfaces: every material's specular lobe a third as strong. Its
# references are calibrated on a 0.5 deg grid and resampled onto the scans' step.
#
# A test rig of the matrix (benchmarks/rigs.py): its keys are laid over configs/sensor.yaml
# (sensor:); specular_factor multiplies every material's specular lobe.
description: 1 deg scan steps with a repeated end, a third of the specular lobe
specular_factor: 0.33
scan: {start_deg: -180, step_deg: 1.0, count: 361}
calibrate: {step_deg: 0.5}
