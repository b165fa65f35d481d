"""Dynamics models of walkers (paper Sec. 3.2 and the appendix)."""
