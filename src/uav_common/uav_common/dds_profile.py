r"""Fast DDS profiles for a graph split across hosts (the LAN profile). Pure Python.

    ros2 run uav_common dds_profile --address 192.168.1.10 --peer 192.168.1.20 \\
        --out ~/uav_lan.xml
    export UAV_DDS_PROFILE=~/uav_lan.xml        # before `source env.sh`, on both hosts

The default stays ``config/fastdds_loopback.xml`` (nothing leaves the machine). The LAN profile:

- UDPv4 only, bound to this host's ``address`` (one interface of the LAN; nothing else is
  used), and **no shared memory**: only UDP reaches another host, so the profile offers Fast
  DDS no shared-memory locator to prefer for a peer it might take for local;
- unicast discovery: metatraffic on ``address``, initial peers = ``address`` itself (the
  other processes of this host) and every ``--peer`` (the other hosts), probed on the ports of
  participant ids 0..31; no multicast (it needs routes and switches that forward it);
- the same 5 s lease as the loopback profile (a killed node leaves the graph within seconds).

Lock-step needs no clock synchronisation (every message carries the sim's stamp); real time
across hosts does (README, "Two hosts").
"""
import argparse
import ipaddress
import os
from pathlib import Path
import sys

_TEMPLATE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- uav_rl LAN profile for {address} (peers: {peer_list}); written by
     `ros2 run uav_common dds_profile` (uav_common/dds_profile.py says why each setting). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>uav_udp_lan</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>{address}</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="uav_lan_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>uav_udp_lan</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>5</sec></leaseDuration>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>{address}</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
{peers}
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>{address}</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
"""What Fast DDS reads its profile from; ``env.sh`` sets it (the loopback profile, or the LAN
profile named by ``UAV_DDS_PROFILE``)."""


def require_profile(prog):
    """Exit (code 2) naming ``prog`` when no Fast DDS profile is set in the environment.

    Every script of the project that starts a DDS participant calls it first: without a
    profile Fast DDS binds every interface (0.0.0.0) and its discovery leaves the machine.
    """
    if not os.environ.get(PROFILE_VARIABLE):
        sys.stderr.write(f'{prog}: source env.sh first (no DDS profile: {PROFILE_VARIABLE} '
                         'is not set, and without it the traffic would not stay on '
                         'loopback)\n')
        sys.exit(2)


def _ipv4(text, what):
    try:
        addr = ipaddress.IPv4Address(text)
    except ValueError:
        raise ValueError(f'{what} {text!r} is not an IPv4 address') from None
    if addr.is_unspecified or addr.is_multicast:
        raise ValueError(f'{what} {text}: expected the unicast address of one interface')
    return str(addr)


def lan_profile(address, peers):
    """XML text of the LAN profile of the host at ``address`` with the other hosts ``peers``."""
    address = _ipv4(address, '--address')
    peers = [_ipv4(p, '--peer') for p in peers]
    if not peers:
        raise ValueError('give at least one --peer (the address of another host)')
    if address in peers:
        raise ValueError(f'--peer {address} is this host\'s own --address')
    locators = '\n'.join(f'            <locator><udpv4><address>{a}</address></udpv4></locator>'
                         for a in [address, *peers])
    return _TEMPLATE.format(address=address, peer_list=', '.join(peers), peers=locators)


def main(argv=None):
    """``dds_profile``: write the LAN profile; exit 2 on a bad address."""
    parser = argparse.ArgumentParser(prog='dds_profile', description=__doc__.splitlines()[0])
    parser.add_argument('--address', required=True, help="this host's address on the LAN")
    parser.add_argument('--peer', action='append', default=[],
                        help='address of another host of the graph (repeat for several)')
    parser.add_argument('--out', required=True, help='profile file to write')
    args = parser.parse_args(argv)
    try:
        text = lan_profile(args.address, args.peer)
    except ValueError as exc:
        sys.stderr.write(f'dds_profile: error: {exc}\n')
        return 2
    out = Path(args.out).expanduser()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f'wrote {out}: export UAV_DDS_PROFILE={out} before `source env.sh`')
    return 0


if __name__ == '__main__':
    sys.exit(main())
