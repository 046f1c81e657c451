"""The schema room: what an experiment YAML may say (``config``: dataclasses, loading, validation that names the
field and the fix) and the registries it is checked against (``registry``: one ``DatasetEntry`` per
``data.dataset``, one ``ModelEntry`` per ``model.type``; ``model_types``: the built-in model types). It changes
when a config field or a registry contract changes; it imports no data assembly, trainer or protocol."""
