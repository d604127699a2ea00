"""SupervisorOutput.record() (safety/messages.py): the decision log's entry, every key the log
readers use, JSON-ready (non-finite numbers as strings)."""

from __future__ import annotations

import json
import math

import numpy as np

from safety.actions import Action, Reason
from safety.messages import SupervisorOutput


def test_that_the_record_holds_the_decision_and_its_reasons_json_ready():
    out = SupervisorOutput(t_s=math.inf, action=Action.HOLD,
                           q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), thrust_norm=0.42,
                           source="hold", triggers=(Reason.FENCE_PREDICTED,),
                           activated=(Reason.FENCE_PREDICTED,), cleared=(Reason.LOOP_LATE,),
                           measures={"fence_inside_m": 0.12, "age_pose_s": math.nan})
    rec = out.record()
    assert rec == {
        "t_s": "inf", "action": "HOLD", "source": "hold", "q_wxyz": [1.0, 0.0, 0.0, 0.0],
        "thrust_norm": 0.42, "triggers": ["FENCE_PREDICTED"],
        "messages": [Reason.FENCE_PREDICTED.message], "activated": ["FENCE_PREDICTED"],
        "cleared": ["LOOP_LATE"], "measures": {"fence_inside_m": 0.12, "age_pose_s": "nan"}}
    json.dumps(rec, allow_nan=False)
