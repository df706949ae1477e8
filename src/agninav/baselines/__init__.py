"""Baselines from the paper's comparison that are not part of AgniNav itself.

- :mod:`agninav.baselines.orb_vocabulary`: an ORB vocabulary in DBoW2's text format (the format of
  ORB-SLAM3's ``ORBvoc.txt``), built from the project's own renders of training scenes.
- :mod:`agninav.baselines.orbslam`: a thin wrapper of ORB-SLAM3 (``pyorbslam3``, GPL-3.0, the optional
  extra ``pip install -e '.[orbslam]'``), imported lazily.
"""
