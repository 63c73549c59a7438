# A rig with twice the built-in sensor's noise, in front of glossier surfaces: every
# material's specular lobe three times as strong (a different surface law: the light comes
# back more from the surface's normal, less from its diffuse part).
#
# A test rig of the matrix (benchmarks/rigs.py): its keys are laid over configs/sensor.yaml
# (sensor:); specular_factor multiplies every material's specular lobe.
description: twice the noise, three times the specular lobe
sensor:
  electronics: {noise_sigma_v: 0.2}
specular_factor: 3.0
