# Twenty connector receptacles (the paper's connector set, extended), openings in mm.
# Dimensions follow the connector standards' receptacle openings, simplified to prisms:
# D-sub and DVI shells are plain trapezoids, pin fields are left out, tongues, pins and
# latch notches that key a plug are kept. Each outline is in its hole's frame (x along the
# long axis); the loader re-centres it on the opening's area centroid. Features: "solid"
# rises from the floor up to depth_mm below the plate top (tongues, pins, inserts); "slot"
# is an extra cavity from the top down to depth_mm (latch notches, keyways).
name: connectors
description: twenty common connector receptacles on a raised panel
table_z_mm: 0.0
plate:
  size_mm: [240.0, 130.0]
  top_z_mm: 65.0
  placement:
    xy_mm: [400.0, 0.0]
    yaw_deg: 0.0
    randomize:
      x_mm: [-30.0, 30.0]
      y_mm: [-30.0, 30.0]
      yaw_deg: [-20.0, 20.0]
defaults:
  clearance_mm: 0.2
  chamfer_mm: 0.3
holes:
  # --- row 1: display connectors -------------------------------------------------------
  - name: hdmi
    at: [-90.0, 45.0]
    depth_mm: 8.0
    # HDMI type A: 14 wide for the top 3 mm, tapering to 10 at the bottom, with its
    # contact tongue in the middle, 1.2 mm behind the face.
    outline: {polygon: [[-5.0, 0.0], [5.0, 0.0], [7.0, 1.55], [7.0, 4.55], [-7.0, 4.55], [-7.0, 1.55]]}
    features:
      - name: tongue
        kind: solid
        depth_mm: 1.2
        outline: {rect: [10.0, 1.0], at: [0.0, 2.6]}
  - name: mini-hdmi
    at: [-45.0, 45.0]
    depth_mm: 7.0
    # HDMI type C: 10.4 x 2.4, the lower corners cut at 45 degrees.
    outline: {polygon: [[-4.2, -1.2], [4.2, -1.2], [5.2, -0.2], [5.2, 1.2], [-5.2, 1.2], [-5.2, -0.2]]}
  - name: displayport
    at: [0.0, 45.0]
    depth_mm: 8.0
    # 16.1 x 4.76 with one chamfered corner; the contact tongue sits below the middle.
    outline: {polygon: [[-8.05, -2.38], [8.05, -2.38], [8.05, 1.18], [6.85, 2.38], [-8.05, 2.38]]}
    features:
      - name: tongue
        kind: solid
        depth_mm: 1.5
        outline: {rect: [12.0, 1.0], at: [0.0, -0.6]}
  - name: dvi
    at: [45.0, 45.0]
    depth_mm: 8.0
    # DVI-D shell: a trapezoid 26 wide at the top, 23.2 at the bottom, 8 high.
    outline: {polygon: [[-11.6, -4.0], [11.6, -4.0], [13.0, 4.0], [-13.0, 4.0]]}
  - name: vga
    at: [90.0, 45.0]
    depth_mm: 7.0
    # DE-15 shell: a trapezoid 16.9 wide at the top, 14.0 at the bottom, 8.4 high.
    outline: {polygon: [[-7.0, -4.2], [7.0, -4.2], [8.45, 4.2], [-8.45, 4.2]]}
  # --- row 2: USB -----------------------------------------------------------------------
  - name: usb-a
    at: [-90.0, 15.0]
    depth_mm: 10.0
    outline: {rect: [12.5, 5.7]}
    features:
      # Off-centre contact tongue: a flipped plug lands on it.
      - name: tongue
        kind: solid
        depth_mm: 1.0
        outline: {rect: [11.0, 2.0], at: [0.0, 1.1]}
  - name: usb-b
    at: [-45.0, 15.0]
    depth_mm: 9.0
    # 8.45 x 7.78 with the two upper corners chamfered, a square tongue in the middle.
    outline:
      polygon: [[-4.22, -3.89], [4.22, -3.89], [4.22, 2.39], [2.72, 3.89], [-2.72, 3.89], [-4.22, 2.39]]
    features:
      - name: tongue
        kind: solid
        depth_mm: 1.5
        outline: {rect: [5.0, 2.6], at: [0.0, -0.3]}
  - name: usb-c
    at: [0.0, 15.0]
    depth_mm: 7.0
    outline: {stadium: [8.34, 2.56]}
    features:
      - name: tongue
        kind: solid
        depth_mm: 1.0
        outline: {rect: [6.6, 0.7]}
  - name: micro-usb
    at: [45.0, 15.0]
    depth_mm: 5.0
    # Micro-B: 6.85 x 1.8, the lower corners cut.
    outline: {polygon: [[-2.75, -0.9], [2.75, -0.9], [3.43, -0.2], [3.43, 0.9], [-3.43, 0.9], [-3.43, -0.2]]}
  - name: mini-usb
    at: [90.0, 15.0]
    depth_mm: 7.0
    # Mini-B: 6.8 x 3.0, the upper corners cut.
    outline: {polygon: [[-3.4, -1.5], [3.4, -1.5], [3.4, 0.5], [2.4, 1.5], [-2.4, 1.5], [-3.4, 0.5]]}
  # --- row 3: modular, optical, DIN, XLR ------------------------------------------------
  - name: rj45
    at: [-90.0, -15.0]
    depth_mm: 14.0
    outline: {rect: [12.0, 6.8]}
    features:
      # Latch notch on one long side, through the full depth: keys the plug.
      - name: latch
        kind: slot
        depth_mm: 14.0
        outline: {rect: [4.0, 1.5], at: [0.0, 4.0]}
  - name: rj11
    at: [-45.0, -15.0]
    depth_mm: 12.0
    outline: {rect: [9.65, 6.6]}
    features:
      - name: latch
        kind: slot
        depth_mm: 12.0
        outline: {rect: [3.2, 1.5], at: [0.0, 3.9]}
  - name: toslink
    at: [0.0, -15.0]
    depth_mm: 10.0
    # JIS F05: 7.0 x 6.0 with the two upper corners chamfered.
    outline: {polygon: [[-3.5, -3.0], [3.5, -3.0], [3.5, 1.8], [2.3, 3.0], [-2.3, 3.0], [-3.5, 1.8]]}
  - name: ps2
    at: [45.0, -15.0]
    depth_mm: 9.0
    # Mini-DIN 6: a 9.4 bore with the rectangular key block near its lower edge.
    outline: {circle: 9.4}
    features:
      - name: key
        kind: solid
        depth_mm: 2.0
        outline: {rect: [2.0, 1.6], at: [0.0, -3.4]}
  - name: xlr
    at: [90.0, -15.0]
    depth_mm: 10.0
    # Female XLR: the plug's shell goes into the ring around the contact insert; the
    # keyway at the top keys it.
    outline: {circle: 19.0}
    features:
      - name: insert
        kind: solid
        depth_mm: 2.0
        outline: {circle: 15.0}
      - name: keyway
        kind: slot
        depth_mm: 6.0
        outline: {rect: [3.0, 2.0], at: [0.0, 10.0]}
  # --- row 4: round power and signal, mains inlet ----------------------------------------
  - name: dc-5.5-2.1
    at: [-90.0, -45.0]
    depth_mm: 9.0
    outline: {circle: 5.6}
    features:
      - name: pin
        kind: solid
        depth_mm: 1.5
        outline: {circle: 2.0}
  - name: dc-3.5-1.35
    at: [-45.0, -45.0]
    depth_mm: 9.0
    outline: {circle: 3.6}
    features:
      - name: pin
        kind: solid
        depth_mm: 1.5
        outline: {circle: 1.3}
  - name: audio-3.5
    at: [0.0, -45.0]
    depth_mm: 14.0
    outline: {circle: 3.6}
  - name: sma
    at: [45.0, -45.0]
    depth_mm: 4.5
    # Bore of the jack's dielectric with the centre contact standing in it.
    outline: {circle: 4.6}
    features:
      - name: pin
        kind: solid
        depth_mm: 1.0
        outline: {circle: 1.3}
  - name: iec-c14
    at: [90.0, -45.0]
    depth_mm: 15.0
    # IEC 60320 C14 inlet: 24 x 15.5 with the upper corners chamfered, three blades.
    outline: {polygon: [[-12.0, -7.75], [12.0, -7.75], [12.0, 3.75], [8.0, 7.75], [-8.0, 7.75], [-12.0, 3.75]]}
    features:
      - name: live
        kind: solid
        depth_mm: 3.0
        outline: {rect: [2.0, 4.0], at: [-7.0, -1.5]}
      - name: neutral
        kind: solid
        depth_mm: 3.0
        outline: {rect: [2.0, 4.0], at: [7.0, -1.5]}
      - name: earth
        kind: solid
        depth_mm: 3.0
        outline: {rect: [2.0, 4.0], at: [0.0, 3.0]}
pegs:
  # Real plugs for six of the receptacles, in their frames (bt_insert/sim/scene_file.py);
  # every other receptacle gets its negative. A plug shows its mating front to the peg
  # camera: shells round inserts, slots where the receptacle has a tongue, a latch lever,
  # a barrel's bore, the socket holes of a mains connector.
  - name: hdmi
    description: HDMI type A plug, a 13.9 x 4.45 shell round the insert
    mates: [hdmi]
    outline: {polygon: [[-4.983, 0.05], [4.983, 0.05], [6.95, 1.575], [6.95, 4.5], [-6.95, 4.5], [-6.95, 1.575]]}
    mating_length_mm: 8.0
    housing: {outline: {rect: [21.0, 11.0], at: [0.0, 2.3]}}
    features:
      - name: insert
        kind: recess
        depth_mm: 0.5
        outline: {polygon: [[-4.88, 0.35], [4.88, 0.35], [6.65, 1.722], [6.65, 4.2], [-6.65, 4.2], [-6.65, 1.722]]}
      - name: tongue-slot
        kind: recess
        depth_mm: 7.5
        outline: {rect: [10.4, 1.4], at: [0.0, 2.6]}
  - name: usb-a
    description: USB 2.0 type A plug, a 12 x 4.5 shell with its contact plate on one side
    mates: [usb-a]
    outline: {rect: [12.0, 4.5], at: [0.0, 0.3]}
    mating_length_mm: 10.0
    housing: {outline: {rect: [16.0, 8.0], at: [0.0, 0.3]}}
    features:
      - name: contact-plate
        kind: recess
        depth_mm: 0.3
        outline: {rect: [11.4, 1.6], at: [0.0, -0.85]}
      - name: tongue-cavity
        kind: recess
        depth_mm: 9.5
        outline: {rect: [11.4, 2.3], at: [0.0, 1.1]}
  - name: usb-c
    description: USB type C plug, a 8.25 x 2.45 shell with the slot that takes the tongue
    mates: [usb-c]
    outline: {stadium: [8.25, 2.45]}
    mating_length_mm: 6.5
    housing: {outline: {rect: [12.4, 6.5]}}
    features:
      - name: insert
        kind: recess
        depth_mm: 0.4
        outline: {stadium: [7.65, 1.85]}
      - name: tongue-slot
        kind: recess
        depth_mm: 6.0
        outline: {rect: [6.9, 1.0]}
  - name: rj45
    description: RJ45 (8P8C) plug with its latch lever on one face
    mates: [rj45]
    outline: {rect: [11.6, 6.4]}
    mating_length_mm: 14.0
    features:
      - name: latch
        kind: tab
        setback_mm: 2.0
        outline: {rect: [3.6, 1.25], at: [0.0, 3.825]}
      - name: contacts
        kind: recess
        depth_mm: 0.5
        outline: {rect: [8.0, 0.8], at: [0.0, -2.6]}
  - name: dc-5.5-2.1
    description: DC plug, a 5.5 mm barrel with a 2.1 mm bore
    mates: [dc-5.5-2.1]
    outline: {circle: 5.5}
    mating_length_mm: 9.0
    housing: {outline: {circle: 9.0}}
    features:
      - name: bore
        kind: recess
        depth_mm: 9.5
        outline: {circle: 2.1}
  - name: iec-c13
    description: IEC 60320 C13 connector, its body with three socket holes for the blades
    mates: [iec-c14]
    outline: {polygon: [[-11.75, -7.5], [11.75, -7.5], [11.75, 3.646], [7.896, 7.5], [-7.896, 7.5], [-11.75, 3.646]]}
    mating_length_mm: 14.0
    housing: {outline: {rect: [28.0, 20.0]}}
    features:
      - {name: live, kind: recess, depth_mm: 12.0, outline: {rect: [2.6, 4.6], at: [-7.0, -1.5]}}
      - {name: neutral, kind: recess, depth_mm: 12.0, outline: {rect: [2.6, 4.6], at: [7.0, -1.5]}}
      - {name: earth, kind: recess, depth_mm: 12.0, outline: {rect: [2.6, 4.6], at: [0.0, 3.0]}}
