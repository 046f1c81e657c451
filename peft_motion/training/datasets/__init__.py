"""The data-assembly room: one plug-in per kind of dataset, each registering its ``DatasetEntry`` on import and
building an experiment's source/target/validation/test sets from the readers of ``peft_motion.data``
(``windows``: trajectory windows for the heatmap task, SDD / the generated world / inD / TrajNet; ``level5``:
Level 5 rasters for the planner, with ``closed_loop`` and ``closed_loop_metrics``). It changes when a dataset is
added or read differently; it knows the schema, not the trainer or the protocol."""
