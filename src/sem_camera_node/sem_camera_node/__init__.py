"""The SEM column.

Scans frames from a simulated (default) or real microscope and publishes them with the column
state they were scanned with; obeys working-distance and focus-step commands.
"""
