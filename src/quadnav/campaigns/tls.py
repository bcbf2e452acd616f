"""TLS for campaigns on a cluster: the client's :class:`distributed.security.Security`, checked
before anything is written, and what a failed handshake means, in one line.

Dask's TLS is mutual: the scheduler, its workers and each client hold a certificate signed by
the cluster's CA and check one another's. :func:`tls_security` builds the client's side from
the ``--tls-ca-file``, ``--tls-cert`` and ``--tls-key`` files of ``quadnav campaign`` (or from
Dask's ``distributed.comm.tls.*`` configuration), with encryption required; :func:`check_tls`
reads every file first so that a missing, unreadable or wrong one is reported by name rather
than as a Dask traceback (or an OpenSSL passphrase prompt) once the campaign has started.
"""

from __future__ import annotations

import ipaddress
import os
import re
import ssl
import stat
from typing import Any

from .spec import CampaignError

__all__ = [
    "SECURITY_LABELS",
    "check_tls",
    "is_loopback",
    "tls_cause",
    "tls_failure",
    "tls_security",
]


def is_loopback(host: str) -> bool:
    """True for localhost, 127.0.0.0/8 and ::1 (names are not resolved)."""
    name = host.strip("[]").lower()
    if name in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


#: Largest certificate or key file read (a PEM bundle of a few hundred certificates).
_PEM_MAX_BYTES = 1 << 20


def _pem_text(value: Any, label: str) -> str:
    """The text of one PEM setting: a file's content, or the PEM text itself (as
    :meth:`distributed.security.Security.temporary` keeps it in memory)."""
    if not isinstance(value, (str, os.PathLike)):
        raise CampaignError(label, f"must be the path of a PEM file, got {type(value).__name__}")
    path = os.fspath(value)
    if not isinstance(path, str):
        raise CampaignError(label, f"must be the path of a PEM file, got {path!r}")
    if "\n" in path:
        return path
    if not path.strip():
        raise CampaignError(label, "is empty; give the path of a PEM file")
    if "\0" in path:
        raise CampaignError(label, f"{path!r} holds a NUL character")
    try:
        info = os.stat(path)
        if stat.S_ISDIR(info.st_mode):
            raise CampaignError(label, f"{path!r} is a folder, not a PEM file")
        if not stat.S_ISREG(info.st_mode):
            raise CampaignError(label, f"{path!r} is not a regular file")
        with open(path, "rb") as f:
            data = f.read(_PEM_MAX_BYTES + 1)
    except OSError as err:
        raise CampaignError(label, f"cannot read {path!r} ({err.strerror or err})") from None
    if len(data) > _PEM_MAX_BYTES:
        raise CampaignError(label, f"{path!r} is larger than 1 MiB; not a PEM file")
    return data.decode("latin-1")


class _Passphrase(Exception):
    """Raised by the password callback: the key is encrypted."""


def _no_passphrase() -> str:
    raise _Passphrase


def check_tls(security, labels: dict[str, str]) -> None:
    """Check the client side of ``security`` before anything is written: every file readable,
    a CA and a certificate present, the key unencrypted and matching the certificate."""
    ca, cert, key = security.tls_ca_file, security.tls_client_cert, security.tls_client_key
    for name, value in (("ca", ca), ("cert", cert)):
        if not value:
            raise CampaignError(
                labels[name],
                "is not set; a tls:// connection needs the CA file and this client's certificate",
            )
    ca_text = _pem_text(ca, labels["ca"])
    cert_text = _pem_text(cert, labels["cert"])
    key_text = cert_text if key is None else _pem_text(key, labels["key"])
    key_label = labels["cert"] if key is None else labels["key"]
    if "-----BEGIN CERTIFICATE-----" not in ca_text:
        raise CampaignError(labels["ca"], f"{_shown(ca)} holds no PEM certificate")
    if "-----BEGIN CERTIFICATE-----" not in cert_text:
        raise CampaignError(labels["cert"], f"{_shown(cert)} holds no PEM certificate")
    if "PRIVATE KEY-----" not in key_text:
        if key is None:
            raise CampaignError(
                labels["cert"],
                f"{_shown(cert)} holds no private key; give the key file ({labels['key']})",
            )
        raise CampaignError(labels["key"], f"{_shown(key)} holds no PEM private key")
    encrypted = CampaignError(
        key_label,
        f"the key in {_shown(key if key is not None else cert)} is encrypted with a passphrase, "
        "which Dask cannot ask for; use an unencrypted copy (openssl pkey -in KEY -out COPY) "
        "readable only by you",
    )
    if "ENCRYPTED" in key_text:
        raise encrypted
    in_memory = any("\n" in os.fspath(v) for v in (ca, cert, key) if v is not None)
    if not in_memory:
        ctx = ssl.create_default_context(ssl.Purpose.SERVER_AUTH)
        try:
            ctx.load_verify_locations(cafile=os.fspath(ca))
        except (ssl.SSLError, OSError) as err:
            raise CampaignError(
                labels["ca"], f"{_shown(ca)} cannot be used as a CA ({_ssl_reason(err)})"
            ) from None
        try:
            ctx.load_cert_chain(
                os.fspath(cert), None if key is None else os.fspath(key), password=_no_passphrase
            )
        except _Passphrase:
            raise encrypted from None
        except (ssl.SSLError, OSError) as err:
            if "KEY_VALUES_MISMATCH" in str(err):
                raise CampaignError(
                    key_label, f"{_shown(key or cert)} is not the private key of {_shown(cert)}"
                ) from None
            raise CampaignError(
                labels["cert"],
                f"{_shown(cert)} and its key cannot be loaded ({_ssl_reason(err)})",
            ) from None
    try:
        context = security.get_connection_args("client")["ssl_context"]
    except (ssl.SSLError, OSError, ValueError) as err:
        raise CampaignError(
            "--scheduler", f"Dask cannot use these TLS settings ({_ssl_reason(err)})"
        ) from None
    if context is None:  # pragma: no cover - guarded by the checks above
        raise CampaignError("--scheduler", "Dask made no TLS context from these settings")


def _shown(value: Any) -> str:
    text = os.fspath(value)
    return "the PEM text given" if "\n" in text else repr(text)


def _ssl_reason(err: BaseException) -> str:
    """OpenSSL's short reason (``KEY_VALUES_MISMATCH``), also out of a message Dask wrapped."""
    reason = getattr(err, "reason", None) or getattr(err, "strerror", None)
    if not reason:
        m = re.search(r"\[SSL: ([A-Z0-9_]+)\]", str(err))
        reason = m.group(1) if m else str(err)
    return str(reason).splitlines()[0][:160] if str(reason) else type(err).__name__


#: Where each client TLS setting comes from, for messages: the command's flags ...
_FLAG_LABELS = {"ca": "--tls-ca-file", "cert": "--tls-cert", "key": "--tls-key"}
#: ... or Dask's configuration.
_CONFIG_LABELS = {
    "ca": "distributed.comm.tls.ca-file",
    "cert": "distributed.comm.tls.client.cert",
    "key": "distributed.comm.tls.client.key",
}
#: ... or a Security given to :func:`run_campaign`.
SECURITY_LABELS = {
    "ca": "security.tls_ca_file",
    "cert": "security.tls_client_cert",
    "key": "security.tls_client_key",
}


def tls_security(
    ca_file: str | os.PathLike | None = None,
    cert: str | os.PathLike | None = None,
    key: str | os.PathLike | None = None,
):
    """A checked client :class:`distributed.security.Security` for a ``tls://`` scheduler.

    Parameters
    ----------
    ca_file : path
        PEM file of the certificate authority that signed the scheduler's and workers'
        certificates (the ``--tls-ca-file`` of ``quadnav campaign``).
    cert : path
        PEM certificate of this client, signed by a CA the scheduler trusts (``--tls-cert``).
    key : path, optional
        Its private key, unencrypted PEM (``--tls-key``); omit it when ``cert`` holds the key.

    With none of the three, Dask's own configuration is used (``distributed.comm.tls.ca-file``,
    ``distributed.comm.tls.client.cert`` and ``distributed.comm.tls.client.key``, from its YAML
    files or ``DASK_DISTRIBUTED__COMM__TLS__...`` variables). Encryption is required either way.

    Raises
    ------
    CampaignError
        One line naming the setting and the file: missing, unreadable, not PEM, an encrypted
        key, a key that does not match the certificate, or no TLS settings at all.
    """
    from distributed.security import Security

    if ca_file is None and cert is None and key is None:
        import dask

        if not dask.config.get(_CONFIG_LABELS["ca"], None) or not dask.config.get(
            _CONFIG_LABELS["cert"], None
        ):
            raise CampaignError(
                "--scheduler",
                "a tls:// scheduler needs this client's TLS files: pass --tls-ca-file CA "
                "--tls-cert CERT [--tls-key KEY], or set Dask's distributed.comm.tls.ca-file "
                "and distributed.comm.tls.client.cert (and .key)",
            )
        labels = _CONFIG_LABELS
        kwargs: dict[str, Any] = {}
    else:
        if ca_file is None or cert is None:
            name = "--tls-ca-file" if ca_file is None else "--tls-cert"
            raise CampaignError(
                name,
                "is needed too: a tls:// connection takes --tls-ca-file (the CA that signed the "
                "scheduler's certificate) and --tls-cert (this client's certificate), and "
                "--tls-key unless the key is in the --tls-cert file",
            )
        labels = _FLAG_LABELS
        kwargs = {"tls_ca_file": ca_file, "tls_client_cert": cert, "tls_client_key": key}
        for name, value in zip(("ca", "cert", "key"), (ca_file, cert, key), strict=True):
            if value is not None:
                _pem_text(value, labels[name])  # a type or path error names its flag
        kwargs = {k: v if v is None else os.fspath(v) for k, v in kwargs.items()}
    try:
        security = Security(require_encryption=True, **kwargs)
    except ValueError as err:  # e.g. distributed.comm.tls.min-version set to 1.1
        raise CampaignError("distributed.comm.tls", str(err).splitlines()[0]) from None
    check_tls(security, labels)
    return security


def tls_cause(err: BaseException) -> BaseException | None:
    """The TLS failure behind a connection error, if any: the innermost ``ssl.SSLError`` Dask
    wrapped, or its own ``FatalCommClosedError``."""
    found: BaseException | None = None
    e: BaseException | None = err
    for _ in range(10):
        if e is None:
            break
        if isinstance(e, ssl.SSLError) or (
            found is None and type(e).__name__ == "FatalCommClosedError"
        ):
            found = e
        e = e.__cause__ or e.__context__
    return found


def tls_failure(address: str, err: BaseException) -> str:
    """What a failed TLS handshake means, in one line."""
    text = str(err)
    if isinstance(err, ssl.SSLCertVerificationError) or "CERTIFICATE_VERIFY_FAILED" in text:
        detail = getattr(err, "verify_message", None) or "certificate verify failed"
        return (
            f"this client does not trust the certificate of {address} ({detail}): "
            "--tls-ca-file must be the CA that signed the scheduler's certificate"
        )
    if re.search(r"ALERT_(UNKNOWN_CA|BAD_CERTIFICATE|CERTIFICATE_[A-Z]+)", text.upper()):
        return (
            f"{address} refused this client's certificate ({_ssl_reason(err).lower()}): "
            "--tls-cert must be signed by a CA the scheduler trusts"
        )
    if isinstance(err, ssl.SSLEOFError) or "EOF occurred" in text or "UNEXPECTED_EOF" in text:
        # after this client accepted the scheduler's certificate (TLS 1.3): the scheduler hung
        # up, as it does on a certificate it does not accept, before or instead of an alert
        return (
            f"{address} closed the connection during the TLS handshake (most likely it "
            "refused this client's certificate): --tls-cert must be signed by a CA the "
            "scheduler trusts"
        )
    return (
        f"the TLS handshake with {address} failed ({_ssl_reason(err)}); check --tls-ca-file, "
        "--tls-cert and --tls-key against the cluster's certificates"
    )
