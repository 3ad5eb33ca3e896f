"""From a baked twin to what an inspector reads: components, statistics, anomalies, the summary, a
point's multi-view profile and held-out validation."""
