"""Recording a simulated run (the teacher's rounds) in a session folder, and continuing one."""

from __future__ import annotations

import json

import numpy as np

from robot.errors import SessionError
from robot.session.atomic import write_json_atomic
from robot.session.demo_files import DemonstrationReader
from robot.session.lock import exclusive

__all__ = ["SimulatedRuns"]


class SimulatedRuns:
    """The :class:`~robot.session.Session` methods of a simulated run (a mixin: it uses the session's
    manifest, lock, demonstration writer and learner)."""

    @exclusive
    def record_round(self, learner, record, result: dict) -> None:
        """Commit one round of a simulated run: its new (teacher's) demonstrations, the round and the state.

        ``learner``'s demonstrations beyond the session's are the round's new ones.
        """
        manifest = self.manifest
        units = learner.world.units
        new = [units.demonstration_to_task(d) for d in learner.demonstrations[len(manifest["demonstrations"]):]]
        reader = DemonstrationReader(self.task, self.settings.tolerance)
        records = [reader.from_arrays(d.states, d.actions, source=f"<teacher, round {record.iteration}>") for d in new]
        self._write_demos(records, manifest["demonstrations"])
        index = len(manifest["rounds"])
        name = f"rounds/{index:03d}.json"
        write_json_atomic(self.folder / name, result)
        state = learner.state()
        teacher = getattr(learner.world, "teacher", None)
        if teacher is not None and hasattr(getattr(teacher, "rng", None), "bit_generator"):
            state["teacher_rng"] = teacher.rng.bit_generator.state
        manifest["rounds"].append({
            "index": index, "n_demos": record.n_demos, "demonstrated": bool(new),
            "queries": units.to_task(np.reshape(record.queries, (len(record.queries), -1))).tolist(),
            "predicted_success": record.predicted_success, "would_stop": record.would_stop, "file": name,
            "state": state, "record": record.to_dict()})
        manifest["monitor"] = {"n_demos": record.n_demos, "predicted_success": record.predicted_success,
                               "would_stop": record.would_stop, "reproduction_error": record.reproduction_error}
        self._commit(manifest)

    @exclusive
    def resume(self, jobs: int | None = None):
        """The learner of a simulated run, continued where it was recorded, and the round files kept.

        A last round that only validated its query (the run had ended there) is planned again.

        Returns:
            ``(learner, rounds)``: the learner (history, demonstrations and state restored) and
            the contents of the kept rounds' files.
        """
        from planner.loop import RoundRecord

        rounds = [r for r in self._manifest["rounds"] if r["record"] is not None]
        if len(rounds) != len(self._manifest["rounds"]):
            raise SessionError(f"{self.folder}: has rounds of a person's session; continue it with 'session next'")
        if rounds and not rounds[-1]["demonstrated"]:
            rounds = rounds[:-1]
        learner = self.learner(jobs=jobs, state=rounds[-1]["state"] if rounds else {})
        if rounds:
            learner.restore(rounds[-1]["state"])
            teacher = getattr(learner.world, "teacher", None)
            if "teacher_rng" in rounds[-1]["state"] and teacher is not None:
                teacher.rng.bit_generator.state = rounds[-1]["state"]["teacher_rng"]
        learner.history.extend(RoundRecord(**r["record"]) for r in rounds)
        n_init = len(learner.world.initial_starts())
        learner.demonstrated_from.extend(np.asarray(d.start) for d in learner.demonstrations[n_init:])
        files = [json.loads((self.folder / r["file"]).read_text(encoding="utf-8")) for r in rounds]
        manifest = self.manifest
        manifest["rounds"] = manifest["rounds"][: len(rounds)]
        self._commit(manifest)
        return learner, files
