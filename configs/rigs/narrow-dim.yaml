# A rig with a narrower beam and half the gain: lenses with half the built-in sensor's
# acceptance (two-way half-power half-angle about 2 deg, not 3.6), and a weaker LED drive.
# Its returns are narrower and dimmer, so every type's reach is shorter.
#
# A test rig of the matrix (benchmarks/rigs.py): its keys are laid over configs/sensor.yaml
# (sensor:); specular_factor multiplies every material's specular lobe.
description: narrower beam, half the gain
sensor:
  emitter: {half_power_angle_deg: 2.2}
  detector: {half_power_angle_deg: 4.4}
  electronics: {gain_v_m2: 0.25}
