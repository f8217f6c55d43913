"""``python -m stack.certs DIR`` (``make certs``): a throwaway CA, certificates and passwords for
the secure profile of the local stack (docs/security.md). Nothing here is for production PKI.

Writes into DIR (created 0700): ``ca.pem`` (the CA's key is deleted once everything is signed, so
no new certificate can be made from this set), per principal ``<name>.pem`` / ``<name>-key.pem``
(CN = the principal, SAN localhost and 127.0.0.1, for TLS client and server use) and
``<name>.password`` (random), ``users.txt`` (the router's user/password dictionary), and
``vehicle1.key`` (a MAVLink signing key for the demo's vehicle, PX4's layout). Keys and
passwords are mode 0600. Uses the ``openssl`` command (Debian's openssl package).
"""

from __future__ import annotations

import argparse
import os
import secrets
import subprocess
import sys
import tempfile
from pathlib import Path

from gateway.keygen import write_key_file

PRINCIPALS = ("router", "gateway", "mocap", "vehicle_sim", "operator", "viewer")
"""Who the secure profile knows: configs/secure/router.json5's ACL names each."""
DAYS = 30


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def _private(path: Path, data: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(data)


def make_certs(directory: Path, principals: tuple[str, ...] = PRINCIPALS) -> None:
    """Make the whole set in ``directory`` (see the module docstring); OSError or CalledProcessError on failure."""
    directory.mkdir(parents=True, exist_ok=True)
    directory.chmod(0o700)
    curve = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    with tempfile.TemporaryDirectory() as scratch:
        ca_key = Path(scratch) / "ca-key.pem"
        _openssl("req", "-x509", *curve, "-keyout", str(ca_key), "-out", str(directory / "ca.pem"),
                 "-days", str(DAYS), "-subj", "/CN=mpc-hil-gateway local CA")  # fmt: skip
        extensions = Path(scratch) / "ext.cnf"
        extensions.write_text(
            "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
            "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
        )
        users = []
        for name in principals:
            key, request = directory / f"{name}-key.pem", Path(scratch) / f"{name}.csr"
            _openssl("req", *curve, "-keyout", str(key), "-out", str(request), "-subj", f"/CN={name}")
            key.chmod(0o600)
            _openssl(
                "x509", "-req", "-in", str(request), "-CA", str(directory / "ca.pem"), "-CAkey", str(ca_key),
                "-CAserial", str(Path(scratch) / "ca.srl"), "-CAcreateserial", "-out", str(directory / f"{name}.pem"),
                "-days", str(DAYS), "-extfile", str(extensions),
            )  # fmt: skip
            password = secrets.token_urlsafe(18)
            _private(directory / f"{name}.password", password + "\n")
            users.append(f"{name}:{password}\n")
        _private(directory / "users.txt", "".join(users))
    signing_key = directory / "vehicle1.key"
    if not signing_key.exists():
        write_key_file(signing_key)


def main(argv: list[str] | None = None) -> int:
    """Make the set; exit 0, or 2 with the reason."""
    parser = argparse.ArgumentParser(prog="python -m stack.certs", description=__doc__)
    parser.add_argument("directory", type=Path, nargs="?", default=Path("configs/secure/certs"))
    args = parser.parse_args(argv)
    try:
        make_certs(args.directory)
    except (OSError, subprocess.CalledProcessError) as err:
        detail = err.stderr.decode(errors="replace") if isinstance(err, subprocess.CalledProcessError) else err
        print(f"stack.certs: cannot make certificates in {args.directory}: {detail}", file=sys.stderr)
        return 2
    print(f"stack.certs: CA, certificates and passwords for {', '.join(PRINCIPALS)} in {args.directory}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
