"""Gait data: corpus readers, Fourier representation, generator network and the jittable reference.

Conventions (fixed here for the whole package)
---------------------------------------------
Gait arrays hold the six sagittal leg angles in radians, in the *robot* convention and in this order
(see ``mjx_biped.gait.conventions``): right hip, right knee, right ankle, left hip, left knee, left ankle.
"""
