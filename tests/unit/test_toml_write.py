"""settings/toml_write: what `fit` and `thresholds` write reads back as it was."""

from __future__ import annotations

import tomllib

from synthair_companion.settings.toml_write import dumps


def test_dumps_round_trips_with_a_comment_header_and_no_nulls():
    data = {"vehicle": {"name": "x", "mass_kg": 1.25}, "estimator": None,
            "inputs": {"pusher_rpm": [{"message": "ESC_TELEMETRY", "indices": [2]}],
                       "skew_deg": None},
            "model": {"propeller": {"k1": 1.77304e-07, "k3": -0.0409246}, "fuse": [True, False]}}
    text = dumps(data, header="fitted on LOG\n\nsecond line")
    assert text.startswith("# fitted on LOG\n#\n# second line\n\n")
    back = tomllib.loads(text)
    assert back == {"vehicle": data["vehicle"], "model": data["model"],
                    "inputs": {"pusher_rpm": data["inputs"]["pusher_rpm"]}}
    assert tomllib.loads(dumps({"a": 1})) == {"a": 1}
