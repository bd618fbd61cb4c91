"""A throw-away PKI for bench and tests: a CA and leaf certificates made with ``openssl``.

Each leaf has subjectAltName ``DNS:localhost, IP:127.0.0.1`` (plus any ``extra_ips``) and the
common name it is issued for, which the slave's access control matches (``--acl-master-cn``).
Not for clinical use: keys are unencrypted and live in ``directory``.
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path


def _openssl(*args: str, cwd: Path) -> None:
    out = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {out.stderr.strip()[:200]}")


def make_pki(directory: str | Path, names: tuple[str, ...] = ("slave", "master"), days: int = 2,
             extra_ips: tuple[str, ...] = (), ca_name: str = "ca") -> dict[str, dict[str, str]]:
    """Returns ``{"ca": {"cert"}, name: {"cert", "key"}, ...}`` (absolute paths)."""
    if shutil.which("openssl") is None:
        raise RuntimeError("openssl: not installed")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{ca_name}.key", "-out", f"{ca_name}.pem",
             "-days", str(days), "-subj", f"/CN={ca_name}-catheter-test-ca", cwd=d)
    san = ",".join(["DNS:localhost", "IP:127.0.0.1", *(f"IP:{ip}" for ip in extra_ips)])
    (d / "san.cnf").write_text(f"subjectAltName={san}\n")
    out: dict[str, dict[str, str]] = {"ca": {"cert": str(d / f"{ca_name}.pem"), "key": str(d / f"{ca_name}.key")}}
    for n in names:
        _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{n}.key", "-out", f"{n}.csr", "-subj", f"/CN={n}",
                 cwd=d)
        _openssl("x509", "-req", "-in", f"{n}.csr", "-CA", f"{ca_name}.pem", "-CAkey", f"{ca_name}.key",
                 "-CAcreateserial", "-out", f"{n}.pem", "-days", str(days), "-extfile", "san.cnf", cwd=d)
        out[n] = {"cert": str(d / f"{n}.pem"), "key": str(d / f"{n}.key")}
    return out
