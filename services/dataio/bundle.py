"""The bundled sessions: regenerated exactly by ``hapticflow sessions generate``."""

from __future__ import annotations

from pathlib import Path

from schemas.scene import load_scene
from services.dataio.importer import write_report
from services.dataio.real_reach import real_reach_trials
from services.dataio.sessions import SESSIONS_DIR, write_session
from services.dataio.synthetic import DEFAULT_SEED, synth_sessions

KINESIS_SOURCE = SESSIONS_DIR / "sources" / "kinesis" / "rtgData.txt"


def generate_bundle(out_dir: Path = SESSIONS_DIR, seed: int | None = None) -> list[Path]:
    seed = DEFAULT_SEED if seed is None else seed
    scene = load_scene()
    written = []
    for session_id, trials in synth_sessions(scene, seed).items():
        written.append(
            write_session(
                out_dir / "synthetic" / f"{session_id}.mcap",
                session_id,
                trials,
                # the generator's module as the bundled files record it (it moved to services.dataio since;
                # renaming it here would make the regenerated bundle differ from the committed one)
                metadata={"generator": "services.tracker_bridge.synthetic", "seed": str(seed)},
            )
        )
    trials, report = real_reach_trials(scene, KINESIS_SOURCE, seed)
    report.source = str(KINESIS_SOURCE.relative_to(SESSIONS_DIR.parent))  # same text in every clone
    written.append(
        write_session(
            out_dir / "real" / "kinesis-cc25.mcap",
            "kinesis-cc25",
            trials,
            metadata={
                "generator": "services.tracker_bridge.real_reach",  # as recorded: see above
                "seed": str(seed),
                "source": "sessions/sources/kinesis/rtgData.txt (MIT)",
            },
        )
    )
    written.append(write_report([report], out_dir / "real" / "kinesis-cc25.import-report.txt"))
    return written
