"""Personalization: adapting a dynamics model to a new user (paper Sec. 3.2, Algorithm 2)."""
