"""Baselines from the paper's comparison that are not part of AgniNav itself.

- :mod:`agninav.baselines.orb_vocabulary`: an ORB vocabulary in DBoW2's text format (the format of
  ORB-SLAM3's ``ORBvoc.txt``), built from the project's own renders of training scenes.
- :mod:`agninav.baselines.orbslam`: a thin wrapper of ORB-SLAM3 (``pyorbslam3``, GPL-3.0, the optional
  extra ``pip install -e '.[orbslam]'``), imported lazily.
- :mod:`agninav.baselines.global_path`: A* on the scene's occupancy at H_max, the carrot to follow it.
- :mod:`agninav.baselines.orbslam_nav`: the benchmark method ``orbslam3-dwa`` (mapping pass, alignment,
  ORB-SLAM3 in localization mode as the robot's pose, the map's scan, the project's DWA along the path).
"""
