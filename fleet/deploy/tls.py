"""Certificates for a fleet's router links over mutual TLS (``flexmlfd credentials --tls``).

A fresh certificate authority signs one certificate for the router, valid for the names the clients
connect to (``router`` under compose, the ``--endpoint`` host otherwise), and one client certificate
per service (its name as the subject, for client authentication only). The router asks every client
for a certificate of that CA and refuses a link without one (Zenoh's ``enable_mtls``), so a process
that has a service's password but not its certificate, or a certificate of another CA, gets no
session; the clients trust only that CA for the router. Zenoh takes the PEM texts inline
(``*_base64`` keys of ``transport/link/tls``), so the certificates travel inside the ZENOH_CONFIG
files the credentials already are, and no extra file is mounted. The CA's private key is not kept: a
new host or service means new credentials. Made with the ``openssl`` command (no Python dependency
for a one-off step).
"""

from __future__ import annotations

import base64
import ipaddress
import shutil
import subprocess
import tempfile
from pathlib import Path


class TlsError(RuntimeError):
    """The certificates could not be made (no openssl, or it failed)."""


def san(names: list[str]) -> str:
    """subjectAltName for host names and IP addresses."""
    out = []
    for n in names:
        try:
            ipaddress.ip_address(n)
            out.append(f"IP:{n}")
        except ValueError:
            out.append(f"DNS:{n}")
    return "subjectAltName=" + ",".join(out)


def certificates(names: list[str], days: int = 3650, clients: list[str] = ()) -> dict:
    """{"ca": CA certificate, "key": the router's private key, "cert": its certificate, "clients":
    {client: {"key", "cert"}} for each of ``clients``}, PEM text."""
    openssl = shutil.which("openssl")
    if openssl is None:
        raise TlsError("--tls needs the openssl command (Debian: apt-get install openssl)")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
        steps = [
            [
                openssl,
                "req",
                "-x509",
                *ec,
                "-keyout",
                "ca.key",
                "-out",
                "ca.pem",
                "-days",
                str(days),
                "-subj",
                "/CN=flexmlfd fleet CA",
            ],
            [openssl, "req", *ec, "-keyout", "router.key", "-out", "router.csr", "-subj", f"/CN={names[0]}"],
            [
                openssl,
                "x509",
                "-req",
                "-in",
                "router.csr",
                "-CA",
                "ca.pem",
                "-CAkey",
                "ca.key",
                "-CAcreateserial",
                "-out",
                "router.pem",
                "-days",
                str(days),
                "-extfile",
                "ext.cnf",
            ],
        ]
        (d / "ext.cnf").write_text(san(names) + "\n")
        (d / "client.cnf").write_text("extendedKeyUsage=clientAuth\n")
        for i, name in enumerate(clients):
            csr = ["-keyout", f"c{i}.key", "-out", f"c{i}.csr", "-subj", f"/CN={name}"]
            sign = ["-in", f"c{i}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out", f"c{i}.pem"]
            steps.append([openssl, "req", *ec, *csr])
            steps.append([openssl, "x509", "-req", *sign, "-days", str(days), "-extfile", "client.cnf"])
        for argv in steps:
            r = subprocess.run(argv, cwd=d, capture_output=True, text=True)
            if r.returncode != 0:
                raise TlsError(f"openssl {argv[1]} failed: {r.stderr.strip()[-300:]}")
        return {
            "ca": (d / "ca.pem").read_text(),
            "key": (d / "router.key").read_text(),
            "cert": (d / "router.pem").read_text(),
            "clients": {
                name: {"key": (d / f"c{i}.key").read_text(), "cert": (d / f"c{i}.pem").read_text()}
                for i, name in enumerate(clients)
            },
        }


def b64(pem: str) -> str:
    return base64.b64encode(pem.encode()).decode()
