"""The sampled-data run loop and what sits between plant and controller (delay, loss,
compiled warm-up).
"""
