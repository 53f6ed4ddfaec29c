"""Watching a private run from outside: the observer credential a launched run leaves in its results
directory lets ``srmr record --from DIR`` (and ``srmr view DIR``) in, to subscribe only; a watcher
with nothing to hear ends in one line (transport/auth.py, tools/watched.py)."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
from pathlib import Path

import pytest
from background_run import ROOT, SRMR, background_run, stop

from srmr_actors.trace.reader import read_trace
from srmr_actors.transport import keys
from srmr_actors.transport.auth import (
    OBSERVER_KEY,
    ObserverKey,
    Security,
    forget_dictionary,
    read_observer_key,
    write_observer_key,
)
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.config import free_port, zenoh_config
from srmr_actors.transport.network import session_config
from srmr_actors.transport.options import ActorOptions

RUN = "obstest"
SECRET = "5e" * 32


def test_the_observer_key_holds_neither_the_secret_nor_another_roles_password_and_only_its_owner_reads_it(
        tmp_path):
    path = write_observer_key(tmp_path / OBSERVER_KEY, SECRET)
    text = path.read_text()
    assert os.stat(path).st_mode & 0o777 == 0o600 and text.startswith("observer:")
    config = zenoh_config()
    Security(SECRET, "world", RUN).apply(config, access=False)  # every password, as the parts hold them
    dictionary = Path(json.loads(config.get_json("transport/auth/usrpwd/dictionary_file"))).read_text()
    forget_dictionary(config)
    others = [line.split(":")[1] for line in dictionary.split() if not line.startswith("observer:")]
    assert SECRET not in text and len(others) == 2 and not any(p in text for p in others)
    assert read_observer_key(path) == ObserverKey.of(SECRET)
    os.chmod(path, 0o644)
    with pytest.raises(ValueError, match="readable by others"):
        read_observer_key(path)
    os.chmod(path, 0o600)
    path.write_text("observer:not-hex\n")
    with pytest.raises(ValueError, match="does not hold an observer credential"):
        read_observer_key(path)


@pytest.mark.procs
async def test_an_observer_credential_subscribes_but_no_process_of_the_run_accepts_its_puts():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    opts = ActorOptions(run=RUN, endpoint=endpoint, startup_timeout=20)
    forged = [keys.world_ctl(RUN), keys.obs(RUN, 0), keys.act(RUN, 0), keys.agree(RUN, 0),
              keys.view_frames(RUN)]
    async with Bus(session_config(opts, "world", secret=SECRET)) as world, \
            Bus(session_config(opts, [0], secret=SECRET)) as modules:
        heard = {"world": world.subscribe(keys.all_keys(RUN)),
                 "modules": modules.subscribe(keys.all_keys(RUN))}
        async with Bus(session_config(opts, "recorder", observer=ObserverKey.of(SECRET))) as observer:
            seen = observer.subscribe(keys.all_keys(RUN))
            await asyncio.sleep(1.0)
            for key in forged:
                observer.put_raw(key, b"forged")
            world.put_raw(keys.world_ctl(RUN), b"from the world")
            assert (await seen.get(10)).payload in (b"forged", b"from the world")
            await asyncio.sleep(1.0)
        for name, inbox in heard.items():
            got = [(await inbox.get(1)).payload for _ in range(len(inbox))]
            assert b"forged" not in got, f"the {name} process accepted a put of the observer"
        assert b"from the world" in got  # the module process was connected all along


@pytest.mark.procs
@pytest.mark.timeout(240)
def test_srmr_record_from_a_default_runs_directory_records_it_and_a_finished_one_ends_in_one_line(tmp_path):
    out, trace = tmp_path / "run", tmp_path / "watched.mcap"
    with background_run(out, "--episodes", "40") as run:
        p = subprocess.run([*SRMR, "record", "--from", str(out), "--out", str(trace), "--duration", "3"],
                           cwd=ROOT, capture_output=True, text=True, timeout=90, check=False)
        assert p.returncode == 0, p.stdout + p.stderr
        assert run.poll() is None, "the run ended before the recording did: nothing says it was heard live"
        stop(run)
    recorded = read_trace(trace)
    assert recorded.complete and len(recorded.messages) > 0 and recorded.recording["messages"] > 0
    assert {m.key.split("/")[1] for m in recorded.messages} == {_run_id(out)}
    for command in (["record", "--from", str(out), "--out", str(tmp_path / "late.mcap")], ["view", str(out)]):
        p = subprocess.run([*SRMR, *command, "--timeout", "1"], cwd=ROOT, capture_output=True, text=True,
                           timeout=60, check=False)
        assert p.returncode != 0 and len(p.stderr.splitlines()) == 1, p.stderr
        assert "heard nothing of run" in p.stderr and _run_id(out) in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "late.mcap").exists()


@pytest.mark.procs
def test_srmr_record_and_view_given_a_directory_of_no_run_end_in_one_line(tmp_path):
    said = f"{tmp_path} holds no config.json: it is not the results directory of an srmr run"
    for command in (["record", "--from", str(tmp_path), "--out", str(tmp_path / "x.mcap")],
                    ["view", str(tmp_path)]):
        p = subprocess.run([*SRMR, *command], cwd=ROOT, capture_output=True, text=True, timeout=60,
                           check=False)
        assert p.returncode != 0 and p.stderr.splitlines() == [f"srmr {command[0]}: error: {said}"]


def _run_id(out) -> str:
    return json.loads((out / "config.json").read_text())["run_id"]
