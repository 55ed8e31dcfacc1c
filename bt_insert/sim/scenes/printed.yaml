# Eight simple 3D-printed peg/hole pairs (the paper's "3D print" set), 16-22 mm across, and
# a ninth keyed off the rectangle grid.
name: printed
description: eight simple 3D-printed shapes and a keyed disc on a raised plate
table_z_mm: 0.0
plate:
  size_mm: [200.0, 100.0]
  top_z_mm: 65.0
  placement:
    xy_mm: [400.0, 0.0]
    yaw_deg: 0.0
    randomize:
      x_mm: [-40.0, 40.0]
      y_mm: [-40.0, 40.0]
      yaw_deg: [-30.0, 30.0]
defaults:
  clearance_mm: 0.3
  chamfer_mm: 0.5
holes:
  - name: square
    at: [-67.5, 22.5]
    depth_mm: 12.0
    outline: {rect: [18.0, 18.0]}
  - name: triangle
    at: [-22.5, 22.5]
    depth_mm: 12.0
    outline: {regular: {sides: 3, circumradius: 11.5, phase_deg: 90.0}}
  - name: cross
    at: [22.5, 22.5]
    depth_mm: 12.0
    outline:
      polygon: [[-3.5, -10.0], [3.5, -10.0], [3.5, -3.5], [10.0, -3.5], [10.0, 3.5], [3.5, 3.5],
                [3.5, 10.0], [-3.5, 10.0], [-3.5, 3.5], [-10.0, 3.5], [-10.0, -3.5], [-3.5, -3.5]]
  - name: star
    at: [67.5, 22.5]
    depth_mm: 12.0
    outline: {star: {points: 5, outer: 11.5, inner: 5.5}}
  - name: hexagon
    at: [-67.5, -22.5]
    depth_mm: 12.0
    outline: {regular: {sides: 6, circumradius: 10.0}}
  - name: l-shape
    at: [-22.5, -22.5]
    depth_mm: 12.0
    outline: {polygon: [[0.0, 0.0], [20.0, 0.0], [20.0, 6.5], [6.5, 6.5], [6.5, 16.0], [0.0, 16.0]]}
  - name: t-shape
    at: [22.5, -22.5]
    depth_mm: 12.0
    outline:
      polygon: [[-3.25, 0.0], [3.25, 0.0], [3.25, 13.5], [10.0, 13.5], [10.0, 20.0], [-10.0, 20.0],
                [-10.0, 13.5], [-3.25, 13.5]]
  - name: circle
    at: [67.5, -22.5]
    depth_mm: 12.0
    outline: {circle: 18.0}
  # Keyed off the rectangle grid: a round part keyed by a flat that lies 35 degrees from its
  # own axes, so every 90-degree hypothesis of the minimum-area rectangle (aligned with the
  # flat) misses the mating yaw by 35 degrees or more.
  - name: keyed-disc
    at: [0.0, 0.0]
    depth_mm: 12.0
    outline:
      polygon: [[5.81, -5.50], [6.64, -4.46], [7.29, -3.30], [7.73, -2.05], [7.97, -0.74],
                [7.98, 0.59], [7.77, 1.90], [7.35, 3.16], [6.72, 4.34], [5.91, 5.39],
                [4.94, 6.29], [3.83, 7.02], [2.61, 7.56], [1.32, 7.89], [0.00, 8.00],
                [-1.32, 7.89], [-2.61, 7.56], [-3.83, 7.02], [-4.94, 6.29], [-5.91, 5.39],
                [-6.72, 4.34], [-7.35, 3.16], [-7.77, 1.90], [-7.98, 0.59], [-7.97, -0.74],
                [-7.73, -2.05], [-7.29, -3.30], [-6.64, -4.46], [-5.81, -5.50]]
      rotate_deg: 35.0
clutter:
  - name: spool
    outline: {circle: 50.0}
    at: [250.0, 130.0]
    height_mm: 30.0
  - name: scraper
    outline: {rect: [90.0, 25.0]}
    at: [560.0, -130.0]
    yaw_deg: -20.0
    height_mm: 6.0
