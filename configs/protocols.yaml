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
