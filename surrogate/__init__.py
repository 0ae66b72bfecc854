"""Gaussian-process surrogates of study outputs, their validation, and adaptive sampling."""
