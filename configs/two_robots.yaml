# configs/room.yaml's room mapped by two robots into one map. Robot 0 starts in the bottom-left
# corner and covers the left half; robot 1 starts in the top-right corner, covers the right half
# (back to its corner) and goes round the pillar. Both drive up and down the middle (x = 188 to 212 cm), so they
# share the landmarks there. They take their stops in turn; both start poses are known in the
# world frame. Lengths in cm, angles in degrees.
#
#   irmap run --config configs/two_robots.yaml

seed: 0                                 # scan noise and odometry errors (robot k's: [seed, k])
sensor: sensor.yaml                     # these three files: next to this one, else irmap's own
targets: targets.yaml
protocols: protocols.yaml

robot:                                  # what the robots share
  radius_cm: 15                         # each trajectory keeps this far from everything
  table_offset_cm: [5, 0]               # the turntable's axis, forward and left of the robot's centre
  sensors: 2

robots:                                 # one entry per robot: its start and its trajectory
  - start: {position_cm: [40, 40], heading_deg: 0}
    trajectory:
      waypoints_cm: [[212, 40], [212, 260], [40, 260], [40, 140], [212, 140]]
      step_cm: 15
  - start: {position_cm: [360, 260], heading_deg: 180}
    trajectory:
      waypoints_cm: [[188, 260], [188, 40], [360, 40], [360, 260], [360, 198], [212, 198], [212, 82],
                     [328, 82], [328, 198]]
      step_cm: 15

scan: {start_deg: -180, step_deg: 0.3, count: 1200}     # a full turn

odometry:                               # Gaussian errors per move: wheel encoders on a hard floor
  forward_percent: 1.0                  # of the distance driven
  lateral_percent: 0.5
  heading_percent_of_turn: 1.0
  heading_deg_per_m: 0.5

references:                             # what the detector knows: the room's surfaces, each
  seed: 0                               # scanned the papers' way (every type, every 2.5 cm)
  window_deg: 75                        # table angles either side of a return's centre
  variants:
    - {material: white_paint, edge_orientations_deg: [-40, -30, -20, -10, 10, 20, 30, 40]}
    - {material: wood, cylinder_radius_cm: 4.8}
    - {material: aluminium, cylinder_radius_cm: 2.5}
  sigma_scale:                          # factors on the detections' standard deviations (a wall's
    plane: {range: 2.0, azimuth: 1.0, azimuth_grows_from_cm: 42}   # fit, the others' references),
    corner: 0.6                         # from benchmarks/spread.py: a wall's azimuth factor grows as
    edge: 3.0                           # the range squared beyond 42 cm (docs/mapping.md, Covariances)
    cylinder: 1.0

mapping:
  mode: slam                            # slam: pose and map in one filter; known: poses given
  confirm_after: 3                      # sightings before a landmark is on the map
  gate_probability: 0.99                # chi-square gate of an association
  new_probability: 0.9999               # a new landmark only outside this wider gate

world:
  materials_from: targets.yaml          # wood, white_paint, grey_paint, aluminium, ...
  room:                                 # seen from inside: its 90 deg vertices are concave corners
    points_cm: [[0, 0], [400, 0], [400, 300], [0, 300]]
    material: white_paint
  walls:                                # extra wall panels over the room's boundary
    - points_cm: [[0.2, 60], [0.2, 240]]     # 2 mm proud of the painted wall (coincident
                                             # surfaces would flicker between materials)
      material: wood
    - points_cm: [[150, 299.8], [250, 299.8]]  # a steel cabinet's side, 2 mm proud
      material: aluminium
  pillars:                              # seen from outside: convex edges
    - points_cm: [[250, 120], [290, 120], [290, 160], [250, 160]]
      material: white_paint
  cylinders:
    - {centre_cm: [120, 80], radius_cm: 4.8, material: wood}      # table leg
    - {centre_cm: [120, 220], radius_cm: 4.8, material: wood}     # table leg
    - {centre_cm: [330, 225], radius_cm: 2.5, material: aluminium} # pipe
