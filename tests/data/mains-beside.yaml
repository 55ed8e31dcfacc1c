# A USB-A receptacle with an IEC 60320 C14 mains inlet beside it. The inlet's shroud is a
# large opening whose three pins stop short of its face: a smaller plug entering it rests
# on the pins a few millimetres down, partly inside an opening that is not its mate.
name: mains-beside
description: USB-A receptacle beside a C14 mains inlet shroud
table_z_mm: 0.0
plate:
  size_mm: [90.0, 50.0]
  top_z_mm: 70.0
  placement:
    xy_mm: [400.0, 0.0]
    yaw_deg: 0.0
    randomize:
      x_mm: [-10.0, 10.0]
      y_mm: [-10.0, 10.0]
      yaw_deg: [-15.0, 15.0]
defaults:
  clearance_mm: 0.2
  chamfer_mm: 0.35
holes:
  - name: usb-a
    at: [-22.0, 0.0]
    depth_mm: 10.0
    outline: {rect: [12.5, 5.7]}
    features:
      - name: tongue
        kind: solid
        depth_mm: 1.0
        outline: {rect: [11.0, 2.0], at: [0.0, 1.1]}
  - name: mains
    at: [14.0, 0.0]
    depth_mm: 12.0
    # C14 shroud: 24.5 x 16 with the two upper corners cut, pins 2.4 mm below the face.
    outline: {polygon: [[-12.25, -8.0], [12.25, -8.0], [12.25, 4.0], [8.25, 8.0], [-8.25, 8.0], [-12.25, 4.0]]}
    features:
      - {name: earth, kind: solid, depth_mm: 2.4, outline: {rect: [2.0, 4.0], at: [0.0, 3.5]}}
      - {name: live, kind: solid, depth_mm: 2.4, outline: {rect: [2.0, 4.0], at: [-7.0, -3.5]}}
      - {name: neutral, kind: solid, depth_mm: 2.4, outline: {rect: [2.0, 4.0], at: [7.0, -3.5]}}
