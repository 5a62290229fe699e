"""Generate an SROS2 keystore (the layout `ros2 security create_keystore` / `create_enclave`
write) with the `cryptography` package, since the sros2 tool is not on PyPI.

    /usr/bin/python3 tools/sros2_keystore.py KEYSTORE            # the suite's three enclaves
    /usr/bin/python3 tools/sros2_keystore.py KEYSTORE /talker --publish chatter

Layout (one CA signs identities and permissions, as sros2 does by default):

    KEYSTORE/public/{ca.cert.pem, identity_ca.cert.pem, permissions_ca.cert.pem}
    KEYSTORE/private/{ca.key.pem, identity_ca.key.pem, permissions_ca.key.pem}
    KEYSTORE/enclaves/{governance.xml, governance.p7s}
    KEYSTORE/enclaves/<enclave>/{cert.pem, key.pem, governance.p7s, permissions.xml,
                                 permissions.p7s, identity_ca.cert.pem, permissions_ca.cert.pem}

Governance and permissions are S/MIME signed (PKCS#7, detached, text) by the permissions CA,
the format the DDS Security builtin Access-Permissions plugin reads. Whether the middleware
can use the keystore at all is a separate question: docs/security.md (the Fast DDS in the
PyPI wheels is built without DDS Security).
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

try:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.hazmat.primitives.serialization import pkcs7
    from cryptography.x509.oid import NameOID
except ImportError:                  # the venv has no cryptography; Debian's python3 has it
    x509 = None

CA_NAME = 'sros2CA'
# An enclave name is an absolute ROS namespace (rcl_validate_enclave_name).
ENCLAVE_NAME = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')
VALIDITY = datetime.timedelta(days=3650)
# The DDS domain ids a grant covers (the ids ROS 2 uses on Linux, as sros2's default).
DOMAIN_RANGE = (0, 230)
# ROS 2 plumbing every node uses: the graph, rosout, parameter events and parameter services
# (request topics rq/<node>/<service>Request, replies rr/<node>/<service>Reply).
ROS_PUBLISH = ('ros_discovery_info', 'rt/rosout', 'rt/parameter_events', 'rr/*')
ROS_SUBSCRIBE = ('ros_discovery_info', 'rt/parameter_events', 'rt/clock', 'rq/*')


@dataclass(frozen=True)
class EnclavePolicy:
    """Which ROS topics an enclave may publish and subscribe (names without the rt/ prefix)."""

    publish: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    dds_publish: tuple[str, ...] = field(default=ROS_PUBLISH)
    dds_subscribe: tuple[str, ...] = field(default=ROS_SUBSCRIBE)

    def publish_topics(self) -> tuple[str, ...]:
        """DDS topic names (ROS topic `x` is DDS topic `rt/x`) this enclave may write."""
        return self.dds_publish + tuple(dds_topic(name) for name in self.publish)

    def subscribe_topics(self) -> tuple[str, ...]:
        """DDS topic names this enclave may read."""
        return self.dds_subscribe + tuple(dds_topic(name) for name in self.subscribe)


# The suite's nodes and their topics (auv_*_node/node.py); only the controller may write
# stern_plane_cmd.
SUITE_ENCLAVES = {
    '/auv/sim': EnclavePolicy(
        publish=('depth', 'depth_pose', 'imu', 'ground_truth', 'stern_plane', 'diagnostics',
                 'clock'),
        subscribe=('stern_plane_cmd',)),
    '/auv/observer': EnclavePolicy(
        publish=('state_estimate', 'diagnostics'),
        subscribe=('depth', 'imu', 'stern_plane', 'stern_plane_cmd')),
    '/auv/controller': EnclavePolicy(
        publish=('stern_plane_cmd', 'depth_setpoint', 'diagnostics'),
        subscribe=('state_estimate', 'ground_truth', 'depth_setpoint')),
}


class KeystoreError(ValueError):
    """A request the keystore cannot honour; its message says what is valid."""


def check_enclave_name(enclave: str) -> None:
    if not ENCLAVE_NAME.fullmatch(enclave):
        raise KeystoreError(f'enclave {enclave!r} is not an absolute ROS namespace such as '
                            '/auv/sim (letters, digits and _ in each part)')


def dds_topic(ros_topic: str) -> str:
    """The DDS topic name of a ROS topic: `rt/` and the absolute name without its slash."""
    return 'rt/' + ros_topic.lstrip('/')


def _domains_xml(indent: str) -> str:
    low, high = DOMAIN_RANGE
    return (f'{indent}<domains>\n{indent}  <id_range>\n{indent}    <min>{low}</min>\n'
            f'{indent}    <max>{high}</max>\n{indent}  </id_range>\n{indent}</domains>\n')


def governance_xml() -> str:
    """The domain rules (sros2's default): join access control on, discovery, liveliness and
    data encrypted, read and write access control on every topic."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/'
        'omg_shared_ca_governance.xsd">\n'
        '  <domain_access_rules>\n'
        '    <domain_rule>\n'
        + _domains_xml('      ') +
        '      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>\n'
        '      <enable_join_access_control>true</enable_join_access_control>\n'
        '      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>\n'
        '      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>\n'
        '      <rtps_protection_kind>SIGN</rtps_protection_kind>\n'
        '      <topic_access_rules>\n'
        '        <topic_rule>\n'
        '          <topic_expression>*</topic_expression>\n'
        '          <enable_discovery_protection>true</enable_discovery_protection>\n'
        '          <enable_liveliness_protection>true</enable_liveliness_protection>\n'
        '          <enable_read_access_control>true</enable_read_access_control>\n'
        '          <enable_write_access_control>true</enable_write_access_control>\n'
        '          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>\n'
        '          <data_protection_kind>ENCRYPT</data_protection_kind>\n'
        '        </topic_rule>\n'
        '      </topic_access_rules>\n'
        '    </domain_rule>\n'
        '  </domain_access_rules>\n'
        '</dds>\n')


def _topics_xml(tag: str, topics: tuple[str, ...]) -> str:
    if not topics:
        return ''
    lines = ''.join(f'            <topic>{escape(topic)}</topic>\n' for topic in topics)
    return f'        <{tag}>\n          <topics>\n{lines}          </topics>\n        </{tag}>\n'


def permissions_xml(enclave: str, policy: EnclavePolicy, not_before: datetime.datetime,
                    not_after: datetime.datetime) -> str:
    """One grant for the enclave's identity (subject CN=<enclave>): allow its topics, deny the
    rest."""
    stamp = '%Y-%m-%dT%H:%M:%S'
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        'xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/'
        'omg_shared_ca_permissions.xsd">\n'
        '  <permissions>\n'
        f'    <grant name="{escape(enclave)}">\n'
        f'      <subject_name>CN={escape(enclave)}</subject_name>\n'
        '      <validity>\n'
        f'        <not_before>{not_before.strftime(stamp)}</not_before>\n'
        f'        <not_after>{not_after.strftime(stamp)}</not_after>\n'
        '      </validity>\n'
        '      <allow_rule>\n'
        + _domains_xml('        ')
        + _topics_xml('publish', policy.publish_topics())
        + _topics_xml('subscribe', policy.subscribe_topics()) +
        '      </allow_rule>\n'
        '      <default>DENY</default>\n'
        '    </grant>\n'
        '  </permissions>\n'
        '</dds>\n')


def _require_cryptography() -> None:
    if x509 is None:
        raise KeystoreError('the cryptography package is missing; run this with an '
                            "interpreter that has it (Debian's /usr/bin/python3 with "
                            'python3-cryptography)')


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _certificate(subject: str, key: ec.EllipticCurvePrivateKey, issuer: str,
                 issuer_key: ec.EllipticCurvePrivateKey, ca: bool,
                 now: datetime.datetime) -> x509.Certificate:
    """An ECDSA P-256 / SHA-256 certificate, as sros2 issues."""
    return (x509.CertificateBuilder()
            .subject_name(_name(subject))
            .issuer_name(_name(issuer))
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(now + VALIDITY)
            .add_extension(x509.BasicConstraints(ca=ca, path_length=1 if ca else None),
                           critical=ca)
            .sign(issuer_key, hashes.SHA256()))


def _write(path: Path, data: bytes | str, private: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    if private:
        path.chmod(0o600)


def _link(path: Path, target: str) -> None:
    if path.is_symlink() or path.exists():
        path.unlink()
    path.symlink_to(target)


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _smime_sign(data: str, cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> bytes:
    """S/MIME clear-signed (detached PKCS#7, text/plain) as the builtin access plugin reads."""
    return (pkcs7.PKCS7SignatureBuilder().set_data(data.encode())
            .add_signer(cert, key, hashes.SHA256())
            .sign(serialization.Encoding.SMIME,
                  [pkcs7.PKCS7Options.Text, pkcs7.PKCS7Options.DetachedSignature]))


def _load_ca(root: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    cert = x509.load_pem_x509_certificate((root / 'public' / 'ca.cert.pem').read_bytes())
    key = serialization.load_pem_private_key((root / 'private' / 'ca.key.pem').read_bytes(),
                                             password=None)
    return cert, key


def create_keystore(root: Path) -> None:
    """The CA (identity and permissions CA in one) and the signed governance; kept if present."""
    _require_cryptography()
    if (root / 'public' / 'ca.cert.pem').exists():
        return
    now = datetime.datetime.now(datetime.timezone.utc)
    key = ec.generate_private_key(ec.SECP256R1())
    cert = _certificate(CA_NAME, key, CA_NAME, key, ca=True, now=now)
    _write(root / 'private' / 'ca.key.pem', _pem_key(key), private=True)
    _write(root / 'public' / 'ca.cert.pem', cert.public_bytes(serialization.Encoding.PEM))
    for role in ('identity_ca', 'permissions_ca'):
        _link(root / 'public' / f'{role}.cert.pem', 'ca.cert.pem')
        _link(root / 'private' / f'{role}.key.pem', 'ca.key.pem')
    governance = governance_xml()
    _write(root / 'enclaves' / 'governance.xml', governance)
    _write(root / 'enclaves' / 'governance.p7s', _smime_sign(governance, cert, key))


def create_enclave(root: Path, enclave: str, policy: EnclavePolicy) -> Path:
    """An enclave's identity (key, certificate CN=<enclave> signed by the CA) and its signed
    permissions; returns its directory."""
    _require_cryptography()
    check_enclave_name(enclave)
    ca_cert, ca_key = _load_ca(root)
    directory = root / 'enclaves' / enclave.lstrip('/')
    now = datetime.datetime.now(datetime.timezone.utc)
    key = ec.generate_private_key(ec.SECP256R1())
    cert = _certificate(enclave, key, CA_NAME, ca_key, ca=False, now=now)
    _write(directory / 'key.pem', _pem_key(key), private=True)
    _write(directory / 'cert.pem', cert.public_bytes(serialization.Encoding.PEM))
    permissions = permissions_xml(enclave, policy, now, now + VALIDITY)
    _write(directory / 'permissions.xml', permissions)
    _write(directory / 'permissions.p7s', _smime_sign(permissions, ca_cert, ca_key))
    up = os.path.relpath(root, directory)
    _link(directory / 'governance.p7s', os.path.join(up, 'enclaves', 'governance.p7s'))
    for role in ('identity_ca', 'permissions_ca'):
        _link(directory / f'{role}.cert.pem', os.path.join(up, 'public', f'{role}.cert.pem'))
    return directory


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('keystore', type=Path)
    parser.add_argument('enclave', nargs='?',
                        help='one enclave to add (default: the suite enclaves '
                        + ', '.join(SUITE_ENCLAVES) + ')')
    parser.add_argument('--publish', nargs='*', default=[], metavar='TOPIC')
    parser.add_argument('--subscribe', nargs='*', default=[], metavar='TOPIC')
    args = parser.parse_args(argv)
    if args.enclave:
        enclaves = {args.enclave: EnclavePolicy(tuple(args.publish), tuple(args.subscribe))}
    else:
        enclaves = SUITE_ENCLAVES
    try:
        for enclave in enclaves:
            check_enclave_name(enclave)
        create_keystore(args.keystore)
        for enclave, policy in enclaves.items():
            print(create_enclave(args.keystore, enclave, policy))
    except (KeystoreError, OSError) as error:
        print(f'sros2_keystore: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
