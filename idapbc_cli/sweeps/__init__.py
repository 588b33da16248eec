"""The sweep layer: grids and point files, the preparation of a system for vectorized evaluation, the
evaluation of chunks, orchestration, the output writers and the merge of shards.
"""
