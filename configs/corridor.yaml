# A corridor 6.0 m long and 1.5 m wide with two square pillars standing off one wall and a
# steel pipe near the other. The robot goes down the corridor and comes back nearer the far
# wall, scanning a full turn every 10 cm. Lengths in cm, angles in degrees.
#
#   irmap run --config configs/corridor.yaml

seed: 0                                 # scan noise and odometry errors
sensor: sensor.yaml                     # these three files: next to this one, else irmap's own
targets: targets.yaml
protocols: protocols.yaml

robot:
  start: {position_cm: [40, 85], heading_deg: 0}
  radius_cm: 15                         # the trajectory keeps this far from everything
  table_offset_cm: [5, 0]               # the turntable's axis, forward and left of the robot's centre
  sensors: 2

trajectory:                             # driven in order: turn towards a waypoint, go straight
  waypoints_cm: [[560, 85], [560, 105], [40, 105]]
  step_cm: 10                           # a scan at most every 10 cm (and after every turn)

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
  materials_from: targets.yaml
  room:
    points_cm: [[0, 0], [600, 0], [600, 150], [0, 150]]
    material: white_paint
  walls:
    - points_cm: [[380, 149.8], [480, 149.8]]   # a wooden door, 2 mm proud of the wall
      material: wood
  pillars:                                      # painted like the walls: convex edges
    - points_cm: [[150, 15], [180, 15], [180, 45], [150, 45]]
      material: white_paint
    - points_cm: [[350, 15], [380, 15], [380, 45], [350, 45]]
      material: white_paint
  cylinders:
    - {centre_cm: [250, 125], radius_cm: 2.5, material: aluminium}   # a pipe
