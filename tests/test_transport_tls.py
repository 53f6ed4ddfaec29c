"""srmr certs, TLS configs, access control and a user's Zenoh config, on loopback (docs/DESIGN.md §5).

The same over several hosts, with whole runs, is in test_multihost.py.
"""

import asyncio
import json
import logging
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509

from srmr_actors.transport.access import role_grants, tls_access
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.certs import Role, ids_label, load_certs, make_certs
from srmr_actors.transport.config import Tls, free_port, zenoh_config
from srmr_actors.transport.network import router_session_config, session_config
from srmr_actors.transport.options import ActorOptions

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).parent.parent


def _get(config, key):
    return json.loads(config.get_json(key))


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    return make_certs(tmp_path_factory.mktemp("certs"), [[0, 1, 2], [3, 4, 5]], sans=["10.1.2.3", "host.lan"])


def test_ids_label_names_runs_of_ids():
    assert ids_label([5, 0, 1, 2]) == "0-2_5" and ids_label([7]) == "7"
    with pytest.raises(ValueError):
        ids_label([])


def test_certs_name_each_role_and_carry_the_sans(certs):
    names = [r.name for r in certs.roles]
    assert names == ["world", "recorder", "replay", "router", "modules-0-2", "modules-3-5"]
    assert load_certs(certs.directory) == certs
    cert = x509.load_pem_x509_certificate((certs.directory / "modules-3-5.pem").read_bytes())
    ca = x509.load_pem_x509_certificate(certs.ca.read_bytes())
    assert cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value == "modules-3-5"
    assert cert.issuer == ca.subject
    cert.verify_directly_issued_by(ca)
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(ip) for ip in sans.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "::1", "10.1.2.3"}
    assert set(sans.get_values_for_type(x509.DNSName)) == {"localhost", "host.lan"}
    assert (certs.directory / "world.key").stat().st_mode & 0o077 == 0, "private keys are for the owner only"
    assert certs.modules_role([3, 4, 5]) == Role("modules-3-5", (3, 4, 5))


@pytest.mark.parametrize(("blocks", "sans", "match"), [
    ([[0, 1], [1, 2]], [], "two module processes"),
    ([], [], "no module ids"),
    ([[0]], ["bad name/x"], "SAN"),
])
def test_certs_refuse_bad_input_and_write_nothing(tmp_path, blocks, sans, match):
    with pytest.raises(ValueError, match=match):
        make_certs(tmp_path / "c", blocks, sans=sans)
    assert not (tmp_path / "c").exists()


def test_certs_never_overwrite_a_runs_ca(certs):
    before = certs.ca.read_bytes()
    with pytest.raises(ValueError, match="already holds"):
        make_certs(certs.directory, [[0]])
    assert certs.ca.read_bytes() == before


def test_a_process_without_its_certificate_is_told_which_are_there(certs):
    with pytest.raises(ValueError, match="module ids 0-5"):
        certs.modules_role(range(6))
    with pytest.raises(ValueError, match="no certificate for role 'viewer'"):
        certs.role("viewer")


def test_grants_confine_each_role_to_its_keys():
    puts, tokens = role_grants(Role("modules-3-4", (3, 4)), "r1")
    assert puts == ["srmr/r1/m/3/act", "srmr/r1/m/3/acts", "srmr/r1/m/3/agree", "srmr/r1/m/3/stats",
                    "srmr/r1/m/4/act", "srmr/r1/m/4/acts", "srmr/r1/m/4/agree", "srmr/r1/m/4/stats"]
    assert tokens == ["srmr/r1/alive/m/3", "srmr/r1/alive/m/4"]
    assert role_grants(Role("world"), "r1") == (["srmr/r1/world/ctl", "srmr/r1/world/turns", "srmr/r1/m/*/obs",
                                                 "srmr/r1/m/*/reward", "srmr/r1/@view/frame"],
                                                ["srmr/r1/alive/world", "srmr/r1/alive/config/*"])
    assert role_grants(Role("recorder"), "r1") == ([], [])


def test_access_control_denies_by_default_and_grants_by_common_name(certs):
    acl = tls_access(certs, "r1")
    assert acl["enabled"] and acl["default_permission"] == "deny"
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert "recorder" not in subjects, "a recorder is granted nothing beyond subscribing"
    assert subjects["modules-0-2"]["cert_common_names"] == ["modules-0-2"]
    rules = {r["id"]: r for r in acl["rules"]}
    assert all(f == ["ingress"] for r in rules.values() if r["id"] != "egress" for f in [r["flows"]])
    assert rules["subscribe"]["messages"] == ["declare_subscriber", "declare_liveliness_subscriber",
                                              "liveliness_query"]


def test_tls_switches_every_endpoint_and_requires_mutual_authentication(certs):
    cert, key = certs.files(certs.role("world"))
    config = zenoh_config(["tcp/127.0.0.1:7447"], ["tls/10.1.2.3:7448"], tls=Tls(certs.ca, cert, key))
    assert _get(config, "listen/endpoints") == ["tls/127.0.0.1:7447"]
    assert _get(config, "connect/endpoints") == ["tls/10.1.2.3:7448"]
    assert _get(config, "transport/link/protocols") == ["tls"]
    assert _get(config, "transport/link/tls/enable_mtls") is True
    assert _get(config, "transport/link/tls/verify_name_on_connect") is True
    with pytest.raises(ValueError, match="--tls DIR"):
        zenoh_config(["tls/127.0.0.1:7447"])


def test_roles_pick_their_certificates_and_topology(certs):
    opts = ActorOptions(run="r1", endpoint="tcp/10.1.2.3:7447", listen="tcp/10.1.2.4:0", tls=str(certs.directory))
    world = session_config(opts, "world")
    assert _get(world, "listen/endpoints") == ["tls/10.1.2.4:0"]
    mods = session_config(opts, [3, 4, 5])
    assert _get(mods, "transport/link/tls/connect_certificate").endswith("modules-3-5.pem")
    assert _get(mods, "connect/endpoints") == ["tls/10.1.2.3:7447"] and _get(mods, "mode") == "peer"
    star = session_config(opts.replace(listen="", router="tcp/10.1.2.9:7447"), "recorder")
    assert _get(star, "mode") == "client" and _get(star, "listen/endpoints") == []
    assert _get(star, "connect/endpoints") == ["tls/10.1.2.9:7447"]
    assert _get(star, "access_control")["enabled"] is True
    router = router_session_config(opts)
    assert _get(router, "mode") == "router" and _get(router, "listen/endpoints") == ["tls/10.1.2.3:7447"]
    with pytest.raises(ValueError, match="no certificate for module ids 0-1"):
        session_config(opts, [0, 1])


def test_a_router_and_a_listen_endpoint_contradict():
    with pytest.raises(ValueError, match="drop --listen or --router"):
        ActorOptions(router="tcp/10.0.0.1:7447", listen="tcp/10.0.0.2:0")


def test_a_users_zenoh_config_lies_under_ours_and_overrides_are_reported(tmp_path, caplog):
    user = tmp_path / "mine.json5"
    user.write_text("{ // a user's own settings\n scouting: { multicast: { enabled: true } },\n"
                    " transport: { link: { tx: { lease: 4321 } } } }\n")
    with caplog.at_level(logging.WARNING, logger="srmr.transport"):
        config = zenoh_config(["tcp/127.0.0.1:7447"], base=user)
    assert _get(config, "transport/link/tx/lease") == 4321, "what we do not set is the user's"
    assert _get(config, "scouting/multicast/enabled") is False, "our safety settings win"
    assert [r.getMessage() for r in caplog.records] == [
        f"zenoh config {user} sets scouting/multicast/enabled to true; srmr uses false"]


def test_a_broken_zenoh_config_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="zenoh config .*bad.json5"):
        zenoh_config([], base=bad)
    with pytest.raises(ValueError, match="zenoh config"):
        zenoh_config([], base=tmp_path / "missing.json5")


async def _exchange(listen_cfg, connect_cfg, n: int = 20) -> int:
    """Messages the listening side receives of ``n`` the connecting side puts (bounded wait)."""
    async with Bus(listen_cfg) as server:
        inbox = server.subscribe("srmr/r1/**")
        async with Bus(connect_cfg) as client:
            for _ in range(50):  # until the link is up, or give up after ~2.5 s
                client.put_raw("srmr/r1/m/0/act", b"probe")
                await asyncio.sleep(0.05)
                if len(inbox):
                    break
            for _ in range(n):
                client.put_raw("srmr/r1/m/0/act", b"x")
            await asyncio.sleep(0.5)
        received = [(await inbox.get(1)).payload for _ in range(len(inbox))]
        return received.count(b"x")


def _tls(certs, role):
    cert, key = certs.files(certs.role(role) if isinstance(role, str) else certs.modules_role(role))
    return Tls(certs.ca, cert, key)


async def test_tls_sessions_with_the_run_ca_exchange_data_and_others_cannot(certs, tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    acl = tls_access(certs, "r1")
    listen = dict(tls=_tls(certs, "world"), access=acl)
    assert await _exchange(zenoh_config([endpoint], **listen),
                           zenoh_config(connect=[endpoint], tls=_tls(certs, [0, 1, 2]))) == 20
    # the ACL: module process 3-5 may not act for module 0, nor a recorder
    for role in ([3, 4, 5], "recorder"):
        assert await _exchange(zenoh_config([endpoint], **listen),
                               zenoh_config(connect=[endpoint], tls=_tls(certs, role))) == 0
    # no certificate at all, or one from another run's CA
    assert await _exchange(zenoh_config([endpoint], **listen), zenoh_config(connect=[endpoint])) == 0
    other = make_certs(tmp_path / "other", [[0, 1, 2]])
    assert await _exchange(zenoh_config([endpoint], **listen),
                           zenoh_config(connect=[endpoint], tls=_tls(other, [0, 1, 2]))) == 0


def test_srmr_certs_splits_modules_as_srmr_run_does(tmp_path):
    done = subprocess.run([sys.executable, "-m", "tools.cli", "certs", str(tmp_path / "c"), "--shape", "5x3",
                           "--procs", "3", "--san", "10.0.0.7"], capture_output=True, text=True, timeout=60,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert "--ids 0-4; --ids 5-9; --ids 10-14" in done.stdout
    again = subprocess.run([sys.executable, "-m", "tools.cli", "certs", str(tmp_path / "c")],
                           capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert again.returncode == 2 and again.stderr.count("\n") == 1 and "already holds" in again.stderr


async def test_sessions_over_a_users_zenoh_config_talk(tmp_path):
    user = tmp_path / "mine.json5"
    user.write_text("{ transport: { link: { tx: { lease: 5000 } } }, listen: { endpoints: ['tcp/[::]:0'] } }")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    assert await _exchange(zenoh_config([endpoint], base=user), zenoh_config(connect=[endpoint], base=user)) == 20
