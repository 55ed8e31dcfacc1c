# An HDMI and a DC jack receptacle, and two plugs: the HDMI plug, and a mini-HDMI plug
# that mates neither (a decoy). The decoy is smaller than the HDMI opening: it enters it
# partly and moves about in it.
name: decoy
description: HDMI and DC receptacles, an HDMI plug and a mini-HDMI decoy
table_z_mm: 0.0
plate:
  size_mm: [90.0, 50.0]
  top_z_mm: 70.0
  placement:
    xy_mm: [400.0, 0.0]
    yaw_deg: 0.0
    randomize:
      x_mm: [-20.0, 20.0]
      y_mm: [-20.0, 20.0]
      yaw_deg: [-30.0, 30.0]
defaults:
  clearance_mm: 0.2
  chamfer_mm: 0.35
holes:
  - name: hdmi
    at: [-18.0, 0.0]
    depth_mm: 8.0
    seating_force_n: 8.0
    outline: {polygon: [[-5.0, 0.0], [5.0, 0.0], [7.0, 1.55], [7.0, 4.55], [-7.0, 4.55], [-7.0, 1.55]]}
  - name: dc-jack
    at: [18.0, 0.0]
    depth_mm: 9.0
    seating_force_n: 6.0
    outline: {circle: 6.3}
    features:
      - {name: pin, kind: solid, depth_mm: 1.5, outline: {circle: 2.0}}
pegs:
  - name: hdmi
    description: HDMI type A plug
    mates: [hdmi]
    outline: {polygon: [[-4.85, 0.1], [4.85, 0.1], [6.8, 1.6], [6.8, 4.45], [-6.8, 4.45], [-6.8, 1.6]]}
    mating_length_mm: 8.0
    housing: {outline: {rect: [21.0, 11.0], at: [0.0, 2.3]}}
  - name: mini-hdmi
    description: HDMI type C plug, a 10.4 x 2.4 shell with its lower corners cut
    mates: []
    outline: {polygon: [[-4.2, -1.2], [4.2, -1.2], [5.2, -0.2], [5.2, 1.2], [-5.2, 1.2], [-5.2, -0.2]]}
    mating_length_mm: 7.0
    housing: {outline: {rect: [16.0, 8.0]}}
