# Two identical USB-A receptacles side by side and an HDMI one, no plugs: every hole gets
# its negative, and the USB-A negative seats in either USB-A receptacle.
name: twin-usb
description: two identical USB-A receptacles and an HDMI one on a small plate
table_z_mm: 0.0
plate:
  size_mm: [110.0, 50.0]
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
  - name: usb-a-left
    at: [-30.0, 0.0]
    depth_mm: 10.0
    outline: {rect: [12.5, 5.7]}
    features:
      - {name: tongue, kind: solid, depth_mm: 1.0, outline: {rect: [11.0, 2.0], at: [0.0, 1.1]}}
  - name: hdmi
    at: [0.0, 0.0]
    depth_mm: 8.0
    outline: {polygon: [[-5.0, 0.0], [5.0, 0.0], [7.0, 1.55], [7.0, 4.55], [-7.0, 4.55], [-7.0, 1.55]]}
  - name: usb-a-right
    at: [30.0, 0.0]
    depth_mm: 10.0
    outline: {rect: [12.5, 5.7]}
    features:
      - {name: tongue, kind: solid, depth_mm: 1.0, outline: {rect: [11.0, 2.0], at: [0.0, 1.1]}}
