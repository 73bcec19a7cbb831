"""The motion-text evaluator: encoders into one space, and the metrics of Guo et al. (FID, R-Precision, MM-Dist)."""
