"""Export every message's JSON Schema (``model_json_schema()``) for peers in other languages."""

from __future__ import annotations

import json
from pathlib import Path

from schemas.lsl import TrialMarker
from schemas.messages import REPLY_MODELS, STREAM_MODELS
from schemas.scene import Scene


def export_json_schemas(out_dir: Path | str) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for model in (*STREAM_MODELS, *REPLY_MODELS):
        schema = model.model_json_schema()
        schema["$id"] = f"hapticflow:{model.schema_id()}"
        path = out / f"{model.__name__}.schema.json"
        path.write_text(json.dumps(schema, indent=2, sort_keys=True) + "\n")
        written.append(path)
    for name, plain in (("Scene", Scene), ("TrialMarker", TrialMarker)):  # a file's, an LSL marker's
        path = out / f"{name}.schema.json"
        path.write_text(json.dumps(plain.model_json_schema(), indent=2, sort_keys=True) + "\n")
        written.append(path)
    return written
