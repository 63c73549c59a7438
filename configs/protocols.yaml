# The papers' experimental protocols, as irmap simulates them. Angles in degrees, lengths in cm.

detection:
  # A target is detectable at a range when its noise-free central reading (the maximum; the
  # dip between the humps for a corner) stands 3 single-sample noise sigmas above the
  # no-target reading (0 V): one un-averaged reading then tells it from nothing.
  floor_v: 0.3
  search_max_cm: 150.0          # farthest range looked at when finding each type's limit

references:                     # one scan per type and range, azimuth 0 (paper A, section 2)
  start_cm: 15.0
  step_cm: 2.5

grids:                          # table angles of the scans
  single: {min_deg: -120.0, max_deg: 120.0, step_deg: 0.15}   # paper A (its figures: up to +-120)
  dual:   {min_deg: -60.0, max_deg: 60.0, step_deg: 0.15}     # paper B: 801 positions

paper_a:                        # one sensor, 30 scans per type
  scans_per_type: 30
  range_min_cm: 15.0            # up to each type's maximum detectable range
  azimuth_min_deg: -45.0
  azimuth_max_deg: 45.0

paper_b:                        # two sensors, 40 scans per type
  scans_per_type: 40
  range_min_cm: 15.0
  # The whole pattern must lie in the window: every maximum of each sensor's scan (both humps
  # of a corner) and, beyond the outermost ones, the flank down to flank_fraction of them,
  # plus margin_deg.
  flank_fraction: 0.8
  margin_deg: 1.0

# Nuisances of the test scans, per protocol: what varies on a real rig between the calibration
# (the references, which stay clean) and a test. Each is drawn per test scan, uniformly in the
# range given, from its own seeded stream; 0 (1 for noise_factor_max) is off. The papers' own
# protocols have them all off; paper-a-hard and paper-b-hard draw the same targets as paper-a
# and paper-b of the same seed, with the nuisances on.
#   target_yaw_deg              corners and edges turned about their vertex by +-this (planes
#                               and cylinders are not: a turned plane is another plane)
#   reflectivity_fraction       each flat face's reflectivity (diffuse and lobe) x [1-f, 1+f],
#                               faces independently; a cylinder's surface likewise
#   gain_drift_fraction         the electronics' gain x [1-f, 1+f], one draw per scan
#   table_offset_deg            the table's zero off by +-this: it records the commanded angle
#                               while it stands at commanded + offset (one draw per scan)
#   jitter_deg                  positioning error's standard deviation, added in quadrature to
#                               the turntable's own (sensor.yaml: turntable.jitter_deg)
#   noise_factor_max            each sample's noise x a factor in [1, this]
#   specular_strength_fraction  the specular lobe's strength x [1-f, 1+f]
#   specular_width_fraction     the lobe's angular width x [1-f, 1+f] (shininess / width^2)
nuisances:
  paper-a: &off
    target_yaw_deg: 0.0
    reflectivity_fraction: 0.0
    gain_drift_fraction: 0.0
    table_offset_deg: 0.0
    jitter_deg: 0.0
    noise_factor_max: 1.0
    specular_strength_fraction: 0.0
    specular_width_fraction: 0.0
  paper-b: *off
  paper-a-hard: &hard            # issue 17's harder level
    target_yaw_deg: 3.0
    reflectivity_fraction: 0.12
    gain_drift_fraction: 0.08
    table_offset_deg: 0.3
    jitter_deg: 0.15
    noise_factor_max: 2.0
    specular_strength_fraction: 0.5
    specular_width_fraction: 0.3
  paper-b-hard: *hard
