"""Play the partner yourself: a local browser app for the Tower task.

A person builds towers from the four blocks the robot arranged; the robot observes the reward
of each tower (never telling the person its target), adapts online and arranges the next
interaction. Pieces:

- :mod:`rili.app.learner` — the online learners (RILI-Transfer, or SILI/RILI learning on),
  split into *propose* (arrange the blocks) and *observe* (score the tower, update), with
  their state as bytes.
- :mod:`rili.app.models` — the trained models a server holds, and the learners made from them.
- :mod:`rili.app.store` — SQLite: sessions, interactions, the learner's state, CSV export.
- :mod:`rili.app.server` — the FastAPI app and its JSON API; ``static/`` holds the page.
- the Tower models it ships in ``rili/models/tower`` are made by ``python -m rili.pretrained train --only tower tower-sili``.
- :mod:`rili.commands.app` — ``rili app`` and ``rili app export``.
"""

CONDITIONS = ("transfer", "sili", "rili")
"""The agents a session can face (the study's conditions): RILI-Transfer, SILI, RILI."""
