"""Autofocus and depth from focus on the SEM image.

Focus measures, servo, Adam, search and model-based focus laws, depth maps and orientation.
"""
