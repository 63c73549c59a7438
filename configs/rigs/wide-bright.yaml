# A rig with a wider beam and twice the gain: a broader LED and photodiode (two-way
# half-power half-angle about 6 deg) and a stronger drive. Its returns are broader and
# brighter (saturated nearer by), its reach longer.
#
# A test rig of the matrix (benchmarks/rigs.py): its keys are laid over configs/sensor.yaml
# (sensor:); specular_factor multiplies every material's specular lobe.
description: wider beam, twice the gain
sensor:
  emitter: {half_power_angle_deg: 6.5}
  detector: {half_power_angle_deg: 13.0}
  electronics: {gain_v_m2: 1.0}
