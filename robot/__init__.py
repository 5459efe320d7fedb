"""The simulated world: tasks, MuJoCo scenes, teachers and rollouts (pinocchio / FCL / MuJoCo live here)."""
