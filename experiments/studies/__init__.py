"""Studies of what the physics and the policies do, not of speed (speed is benchmarks/'s):
whether MJX and MuJoCo's C engine agree (``engine_agreement``), where the physics goes invalid
(``physics_failures``), whether a scripted expert can do the tasks (``scripted_expert``), and
how well a lift policy still grasps when fine-tuning starts (``finetune_start``). Each is
``python -m experiments.studies.<name>`` and writes its JSON under benchmarks/results/."""
