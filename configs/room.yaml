# A 4.0 m x 3.0 m room: painted walls, a varnished wooden panel on one, a steel cabinet's
# side on another, a painted square pillar (convex edges), two table legs and a steel pipe
# (cylinders). The robot drives a loop along the walls, then one round the pillar, scanning
# a full turn every 15 cm. Lengths in cm, angles in degrees.
#
#   irmap run --config configs/room.yaml

seed: 0                                 # scan noise and odometry errors
sensor: sensor.yaml                     # these three files: next to this one, else irmap's own
targets: targets.yaml
protocols: protocols.yaml

robot:
  start: {position_cm: [40, 40], heading_deg: 0}
  radius_cm: 15                         # the trajectory keeps this far from everything
  table_offset_cm: [5, 0]               # the turntable's axis, forward and left of the robot's centre
  sensors: 2

trajectory:                             # driven in order: turn towards a waypoint, go straight
  waypoints_cm: [[360, 40], [360, 260], [40, 260], [40, 140], [212, 140],
                 [212, 82], [328, 82], [328, 198], [212, 198], [212, 82]]
  step_cm: 15                           # a scan at most every 15 cm (and after every turn)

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
