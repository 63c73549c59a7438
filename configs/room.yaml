# A 4.0 m x 3.0 m room: painted walls with a wooden wall on one side, a square pillar
# (convex edges), two table legs and a pipe (cylinders). Lengths in cm, angles in degrees.
# The world part is read by irmap_robot.world.load_world; the session part (robot,
# trajectory, scans, odometry) by the mapping session, still to come.

world:
  materials_from: targets.yaml          # wood, white_paint, grey_paint, aluminium, ...
  room:                                 # seen from inside: its 90 deg vertices are concave corners
    points_cm: [[0, 0], [400, 0], [400, 300], [0, 300]]
    material: white_paint
  walls:                                # extra wall panels over the room's boundary
    - points_cm: [[0.2, 60], [0.2, 240]]     # 2 mm proud of the painted wall (coincident
                                             # surfaces would flicker between materials)
      material: wood
  pillars:                              # seen from outside: convex edges
    - points_cm: [[250, 120], [290, 120], [290, 160], [250, 160]]
      material: grey_paint
  cylinders:
    - {centre_cm: [120, 80], radius_cm: 4.8, material: wood}      # table leg
    - {centre_cm: [120, 220], radius_cm: 4.8, material: wood}     # table leg
    - {centre_cm: [370, 40], radius_cm: 2.5, material: aluminium} # pipe
