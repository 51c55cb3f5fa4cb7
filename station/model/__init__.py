"""Models of the suspended body: the derivation, its generated code, and named variants.

A variant (station.model.variants) says its states, its parameters and how it maps parameter values
and sample times to the six IMU outputs; the estimator takes any variant without being rewritten.
"""
