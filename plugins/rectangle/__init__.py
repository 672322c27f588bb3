"""Detector ``rectangle``: oriented grasping rectangles ranked by a linear SVM-rank.

Seeds 000 (features, SVM-rank, metric) and 001 (dataset, search).  One module per idea:

* :mod:`.features`: per-pixel channels (YCbCr filter bank, height, normal-z, curvature,
  FPFH), fuzzy memberships and the feature vector of a rectangle's three strips;
* :mod:`.search`: the rotated views with integral images, candidate rectangles, the
  first-stage scores, strip histograms and non-maximum suppression;
* :mod:`.detection`: the two-stage search of one object with a trained model;
* :mod:`.ranking`: the pairwise transform within an image and the linear ranker, and the
  model file (plain arrays + JSON, checked at load);
* :mod:`.grading`: physics grades of training rectangles from the simulator;
* :mod:`.training`: training and evaluation on a Cornell-layout directory;
* :mod:`.metric`: the rectangle metric (angle within 30°, intersection over predicted area);
* the hand's collision check against the scene's points is :mod:`grasp_daemon.grasping.hand`;
* :mod:`.detector`: the stage plugin and the rectangle-to-3-D-grasp conversion;
* :mod:`.commands`: ``grasp-daemon train rectangle`` and ``grasp-daemon evaluate rectangle``.
"""
