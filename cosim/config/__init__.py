"""Scenarios: the schema and its checks, loading, --set, the key reference, the initial
state, the generator.
"""
