# Intel NUC back panel: five connector receptacles in a row and their five plugs
# (dimensions in mm, see DESIGN.md).
# Outlines are in each hole's frame (x along the long axis); the loader re-centres them on
# the opening's area centroid. Features: "solid" rises from the floor up to depth_mm below
# the plate top; "slot" is an extra cavity from the top down to depth_mm.
name: nuc-backpanel
description: HDMI-A, USB-A, USB-C, RJ45 and DC jack openings on a raised plate
table_z_mm: 0.0
plate:
  size_mm: [170.0, 60.0]
  top_z_mm: 70.0
  placement:
    xy_mm: [400.0, 0.0]
    yaw_deg: 0.0
    randomize:
      x_mm: [-40.0, 40.0]
      y_mm: [-40.0, 40.0]
      yaw_deg: [-30.0, 30.0]
defaults:
  clearance_mm: 0.2
  chamfer_mm: 0.35
holes:
  # Seating forces are what a typical plug takes past the receptacle's spring contacts
  # and detents; the standards only bound them from above (USB 2.0 Type-A 35 N, HDMI
  # 44 N, RJ45 20 N, USB Type-C 5-20 N, DC barrel 5-20 N), and a used pair needs far
  # less. The executive pushes with at most insertion.seat.force_n (12 N).
  - name: hdmi
    at: [-64.0, 0.0]
    depth_mm: 8.0
    seating_force_n: 10.0
    # 14 wide for the top 3 mm, tapering to 10 at the bottom: the hexagonal "D".
    outline: {polygon: [[-5.0, 0.0], [5.0, 0.0], [7.0, 1.55], [7.0, 4.55], [-7.0, 4.55], [-7.0, 1.55]]}
    features:
      # The contact tongue in the middle of the shell, its front 1.2 mm behind the face.
      - name: tongue
        kind: solid
        depth_mm: 1.2
        outline: {rect: [10.0, 1.0], at: [0.0, 2.6]}
  - name: usb-a
    at: [-32.0, 0.0]
    depth_mm: 10.0
    seating_force_n: 9.0
    outline: {rect: [12.5, 5.7]}
    features:
      # Off-centre contact tongue: a flipped plug lands on it.
      - name: tongue
        kind: solid
        depth_mm: 1.0
        outline: {rect: [11.0, 2.0], at: [0.0, 1.1]}
  - name: usb-c
    at: [0.0, 0.0]
    depth_mm: 7.0
    seating_force_n: 8.0
    seating_travel_mm: 1.2
    # The receptacle shell with the mid-plane contact tongue, its tip 1.5 mm in.
    outline: {stadium: [8.34, 2.56]}
    features:
      - name: tongue
        kind: solid
        depth_mm: 1.5
        outline: {rect: [6.6, 0.7]}
  - name: rj45
    at: [32.0, 0.0]
    depth_mm: 14.0
    seating_force_n: 6.0
    seating_travel_mm: 2.0
    outline: {rect: [12.0, 6.8]}
    features:
      # Latch notch on one long side, through the full depth: keys the plug.
      - name: latch
        kind: slot
        depth_mm: 14.0
        outline: {rect: [4.0, 1.5], at: [0.0, 4.0]}
  - name: dc-jack
    at: [64.0, 0.0]
    depth_mm: 9.0
    seating_force_n: 7.0
    seating_travel_mm: 2.0
    outline: {circle: 6.3}
    features:
      - name: pin
        kind: solid
        depth_mm: 1.5
        outline: {circle: 2.0}
pegs:
  # The plugs, in the frames of the receptacles they mate (see bt_insert/sim/scene_file.py).
  - name: hdmi
    description: HDMI type A plug, a 13.9 x 4.45 shell round the insert with the tongue slot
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
  - name: dc-jack
    description: DC plug, a 5.5 mm barrel with a 2.1 mm bore
    mates: [dc-jack]
    outline: {circle: 5.5}
    mating_length_mm: 9.0
    housing: {outline: {circle: 9.0}}
    features:
      - name: bore
        kind: recess
        depth_mm: 9.5
        outline: {circle: 2.1}
clutter:
  - name: screwdriver
    outline: {rect: [120.0, 14.0]}
    at: [380.0, 135.0]
    yaw_deg: 10.0
    height_mm: 18.0
  - name: cable-reel
    outline: {circle: 60.0}
    at: [220.0, -120.0]
    height_mm: 25.0
  - name: tape
    outline: {circle: 40.0}
    at: [580.0, -125.0]
    height_mm: 12.0
