"""Hole perception: segmentation, localisation, yaw canonicalisation and views.

* :mod:`~bt_insert.perception.segmentation`: the ``Segmenter`` protocol, the classical
  (weightless) default, FastSAM and SAM, ``build_segmenter``.
* :mod:`~bt_insert.perception.localisation`: ``detect_holes`` and ``HoleCandidate``.
* :mod:`~bt_insert.perception.yaw`: theta in [0, 90), canonical crops, the four rotations,
  image angle to world yaw (image angles are counter-clockwise on screen).
* :mod:`~bt_insert.perception.view_capture`: cross and angled view poses, hole and peg views.
* :mod:`~bt_insert.perception.backprojection`, :mod:`~bt_insert.perception.planes`,
  :mod:`~bt_insert.perception.masks`: the numpy and OpenCV building blocks.
"""
