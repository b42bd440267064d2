"""``graspd bench``: what the code costs, measured side by side in one run.

Vision on rendered stereo pairs of the simulated rig (ours against OpenCV's
SimpleBlobDetector, scikit-image and a one-threshold floor), the estimate and control step,
grasps end to end on the embedded rig, and how time grows with image size, trials and
worker processes. ``server.bench.cli`` is the command, ``server.bench.run`` the sections.
"""
