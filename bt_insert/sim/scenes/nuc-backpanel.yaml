# Intel NUC back panel: five connector openings in a row (dimensions in mm, see DESIGN.md).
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
  - name: hdmi
    at: [-64.0, 0.0]
    depth_mm: 8.0
    # 14 wide for the top 3 mm, tapering to 10 at the bottom: the hexagonal "D".
    outline: {polygon: [[-5.0, 0.0], [5.0, 0.0], [7.0, 1.55], [7.0, 4.55], [-7.0, 4.55], [-7.0, 1.55]]}
  - name: usb-a
    at: [-32.0, 0.0]
    depth_mm: 10.0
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
    outline: {stadium: [8.34, 2.56]}
  - name: rj45
    at: [32.0, 0.0]
    depth_mm: 14.0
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
    outline: {circle: 6.3}
    features:
      - name: pin
        kind: solid
        depth_mm: 1.5
        outline: {circle: 2.0}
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
