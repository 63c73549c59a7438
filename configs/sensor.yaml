# One IR emitter/detector pair (modelled on the papers' Matrix Elektronik IRS-U-4A) on a
# stepper rotary table (Arrick RT-12). Every constant of the simulated sensor is here, with
# its unit in its name; irmap converts degrees and centimetres to radians and metres on load.

# A reflex sensor focuses its LED and photodiode through lenses behind 8 mm windows (paper A,
# Fig. 2): the beam is a few degrees wide. Together the two patterns give a two-way beam
# with a half-power half-angle of 3.6 degrees.
emitter:                        # radiation pattern of the IR LED
  pattern: cos_power            # cos_power (cos^m lobe) or gaussian
  half_power_angle_deg: 4.0     # off-axis angle where the radiant intensity halves
detector:                       # acceptance pattern of the photodiode behind its window
  pattern: cos_power
  half_power_angle_deg: 8.0

rays:                           # quadrature of the beam in the scan plane
  step_deg: 0.25                # angle between neighbouring rays of the fan
  cutoff: 0.001                 # the fan stops where emitter x detector gain drops below this

electronics:
  # Output (before the rails) = gain_v_m2 * return + offset_v, where the return is the beam's
  # mean of f(incidence) / distance^2 (1/m^2): a varnished-wood plane filling the beam at
  # normal incidence 1 m away returns about 1 (1.3 with its gloss). With this gain a wood
  # plane saturates at the closest ranges, as in the papers' scans.
  gain_v_m2: 0.5
  # The output stage subtracts the dark level and rests on the 0 V rail: with the emitter off
  # the reading is essentially zero (paper A), and weak returns vanish. The sensitivity
  # potentiometer sets this level, and with it the operating range.
  offset_v: -0.85
  saturation_v: 10.7            # the output saturates here (both papers)
  floor_v: 0.0                  # lower rail
  noise_sigma_v: 0.1            # standard deviation of one sample (paper A: about 0.1 V)
  samples_per_position: 100     # samples averaged at each table position (both papers)
  adc_bits: 8                   # 8-bit A/D converter (both papers)
  adc_min_v: 0.0                # A/D input range: 0..12 V, one step = 47 mV
  adc_max_v: 12.0

turntable:
  separation_cm: 11.0           # centre to centre, two-sensor rig (paper B)
  jitter_deg: 0.02              # standard deviation of the table's positioning error
