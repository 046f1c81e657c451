"""The benchmark room: an experiment's steps (``experiment``: model, pretraining, one adaptation run, evaluation),
the paper's few-shot protocol over methods × N_target × seeds × splits (``protocol``), its results log and tables
(``results``) with paired statistics (``statistics``), provenance digests (``provenance``) and the output folder's
lock (``lock``). It changes when the protocol or its tables change; it asks the registries, never a dataset name."""
