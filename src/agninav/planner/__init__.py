"""Planning: the DRL-DCLP training world, the SAC policy and a footprint-aware DWA baseline.

Only the policy and training code (``dclp``, ``train``) import torch.
"""
