"""Gaussian-process models of the predictor (Matérn-3/2, paper eq. 4)."""
