# The papers' four target primitives (both papers: wood, 120 cm tall) and the materials
# scenes can be made of. Sizes in centimetres.

materials:
  # diffuse: Lambertian reflectivity relative to varnished wood (1.0);
  # specular, shininess: Phong lobe, strength relative to the same and exponent.
  wood:          {diffuse: 1.0, specular: 0.8, shininess: 300}   # varnished: glossy
  white_paint:   {diffuse: 1.3, specular: 0.05, shininess: 10}
  grey_paint:    {diffuse: 0.7, specular: 0.05, shininess: 10}
  aluminium:     {diffuse: 0.35, specular: 2.5, shininess: 60}
  black_plastic: {diffuse: 0.25, specular: 0.4, shininess: 40}

targets:
  plane:    {width_cm: 120.0, material: wood}
  corner:   {wall_length_cm: 60.0, material: wood}    # two walls meeting at 90° (concave)
  edge:     {face_length_cm: 60.0, material: wood}    # a square pillar's 90° vertex (convex)
  cylinder: {radius_cm: 4.8, material: wood}
