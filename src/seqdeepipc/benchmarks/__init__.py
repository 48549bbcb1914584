"""The benchmarks behind ``python -m seqdeepipc.bench`` (one module per family of measurements).

- ``common``: records, repeated timing, devices and precision variants, peak-memory probes;
- ``inputs``: random batches in the docs/batch.md schema, sized for a net;
- ``models``: the nets under test, built once per process and reused across K;
- ``cost``: parameters, GFLOPs per step (torch's FLOP counter), inference peak memory;
- ``latency``: control-step latency, eager / TorchScript / streaming with a per-frame feature cache;
- ``training``: training throughput, its share of the measured matmul peak, training peak memory;
- ``pipeline``: BEV projection, data loader and synthetic generator rates;
- ``report``: the Markdown report, its summary and its targets section.
"""
