"""ns-3 in the loop: the control beacons of a run over an ns-3 802.11p network.

``[channel] backend = "ns3"`` replaces the abstract beacon exchange of
``comm/beacons.py`` by a packet-level one: every vehicle is an ns-3 node with an
802.11p radio set up as ``scripts/ns3_reference.py`` sets it (WIFI_STANDARD_80211p,
ad-hoc non-QoS MAC, constant rate OfdmRate6MbpsBW10MHz, ``channel.tx_power_dbm``,
YANS with Friis at ``channel.carrier_hz`` followed by ns-3's default Nakagami
fading); node positions follow SUMO every step. Each step every vehicle's beacon
(``channel.beacon_bits``, a UDP broadcast) is scheduled at the start of its drawn
slot, ns-3 runs one step, and the beacons of this step that arrived between platoon
vehicles linked in the step's link graph are fed to the inboxes, as the abstract
exchange does; the link's Gilbert-Elliott state still applies on top (it stands
for losses beyond PHY and MAC). A beacon still in a MAC queue at the step's end
arrives too late for that step's inbox and counts as lost.

Data packets stay on the abstract packet network (``routing/network.py``): on
this backend data load does not contend with the control beacons.

The ``ns3`` wheel (PyPI, 3.44, Python bindings through cppyy) is GPL-2.0-only:
an optional extra (``pip install -e '.[ns3]'``) that this MIT project never
bundles; it is imported only when a run asks for this backend. ns-3's simulator is
a process-wide singleton: one ns-3 backend per process at a time.
"""

from __future__ import annotations

import importlib.util

import numpy as np

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.comm.beacons import BeaconExchange
from dynaroute_sumo.comm.linkgraph import LinkGraph
from dynaroute_sumo.config import ChannelConfig

INSTALL_HINT = "pip install -e '.[ns3]' (the ns3 wheel, GPL-2.0-only, an optional extra)"
PARKED_M = 1e7  # where pool nodes without a vehicle wait, far from everyone [m]

_CPP = r"""
#include <cstring>
#include <vector>
namespace dyn_loop {
using namespace ns3;
std::vector<Ptr<Socket>> g_tx;
std::vector<Ptr<ConstantPositionMobilityModel>> g_mob;
std::vector<int> g_rx_receiver, g_rx_sender;  // beacons of the current step received
uint32_t g_bytes = 0;
uint32_t g_step = 0;

void Receive(Ptr<Socket> socket) {
  Address from;
  Ptr<Packet> p;
  int me = socket->GetNode()->GetId();
  while ((p = socket->RecvFrom(from))) {
    uint8_t buf[8];
    p->CopyData(buf, 8);
    int32_t sender;
    uint32_t step;
    std::memcpy(&sender, buf, 4);
    std::memcpy(&step, buf + 4, 4);
    if (step == g_step) {
      g_rx_receiver.push_back(me);
      g_rx_sender.push_back(sender);
    }
  }
}

void DoSend(int32_t k, uint32_t step) {
  std::vector<uint8_t> buf(g_bytes, 0);
  std::memcpy(buf.data(), &k, 4);
  std::memcpy(buf.data() + 4, &step, 4);
  g_tx[k]->Send(Create<Packet>(buf.data(), g_bytes));
}

void Setup(int n, double tx_dbm, double carrier_hz, uint32_t bytes, uint32_t run) {
  Simulator::Destroy();  // a run that ended early may have left its network behind
  RngSeedManager::SetSeed(1);
  RngSeedManager::SetRun(run);
  g_tx.clear();
  g_mob.clear();
  g_rx_receiver.clear();
  g_rx_sender.clear();
  g_bytes = bytes;
  g_step = 0;
  NodeContainer nodes;
  nodes.Create(n);
  MobilityHelper mobility;
  mobility.SetMobilityModel("ns3::ConstantPositionMobilityModel");
  mobility.Install(nodes);
  YansWifiChannelHelper channel;
  channel.SetPropagationDelay("ns3::ConstantSpeedPropagationDelayModel");
  channel.AddPropagationLoss("ns3::FriisPropagationLossModel", "Frequency",
                             DoubleValue(carrier_hz));
  channel.AddPropagationLoss("ns3::NakagamiPropagationLossModel");
  YansWifiPhyHelper phy;
  phy.SetChannel(channel.Create());
  phy.Set("TxPowerStart", DoubleValue(tx_dbm));
  phy.Set("TxPowerEnd", DoubleValue(tx_dbm));
  WifiHelper wifi;
  wifi.SetStandard(WIFI_STANDARD_80211p);
  wifi.SetRemoteStationManager("ns3::ConstantRateWifiManager",
                               "DataMode", StringValue("OfdmRate6MbpsBW10MHz"),
                               "ControlMode", StringValue("OfdmRate6MbpsBW10MHz"));
  WifiMacHelper mac;
  mac.SetType("ns3::AdhocWifiMac");
  NetDeviceContainer devices = wifi.Install(phy, mac, nodes);
  InternetStackHelper internet;
  internet.Install(nodes);
  Ipv4AddressHelper ipv4;
  ipv4.SetBase("10.1.0.0", "255.255.0.0");
  ipv4.Assign(devices);
  TypeId tid = TypeId::LookupByName("ns3::UdpSocketFactory");
  for (int i = 0; i < n; ++i) {
    Ptr<Socket> rx = Socket::CreateSocket(nodes.Get(i), tid);
    rx->Bind(InetSocketAddress(Ipv4Address::GetAny(), 9));
    rx->SetRecvCallback(MakeCallback(&Receive));
    Ptr<Socket> tx = Socket::CreateSocket(nodes.Get(i), tid);
    tx->SetAllowBroadcast(true);
    tx->Connect(InetSocketAddress(Ipv4Address("255.255.255.255"), 9));
    g_tx.push_back(tx);
    g_mob.push_back(nodes.Get(i)->GetObject<ConstantPositionMobilityModel>());
  }
}

void Step(const std::vector<double>& x, const std::vector<double>& y,
          const std::vector<int>& senders, const std::vector<double>& offsets,
          double duration) {
  g_step += 1;
  g_rx_receiver.clear();
  g_rx_sender.clear();
  for (size_t k = 0; k < x.size(); ++k) g_mob[k]->SetPosition(Vector(x[k], y[k], 0.0));
  for (size_t k = 0; k < senders.size(); ++k)
    Simulator::Schedule(Seconds(offsets[k]), &DoSend, (int32_t)senders[k], g_step);
  Simulator::Stop(Seconds(duration));
  Simulator::Run();
}

void Finish() { Simulator::Destroy(); }
}
"""


def ns3_available() -> bool:
    return importlib.util.find_spec("ns") is not None


def _library():
    import cppyy
    from ns import ns  # noqa: F401  (loads the ns-3 libraries and headers)

    if not hasattr(cppyy.gbl, "dyn_loop"):
        cppyy.cppdef(_CPP)
    return cppyy.gbl.dyn_loop, cppyy.gbl.std.vector


class Ns3BeaconExchange(BeaconExchange):
    """:class:`BeaconExchange` with ns-3 deciding which beacons arrive.

    ``capacity``: ns-3 nodes made at the start (vehicles of the run at most); a
    node is bound to a vehicle name when the vehicle first appears and parked far
    away once it has left. Access draws (slot and channel) are the abstract
    exchange's; ns-3 uses only the slot, as the send time within the step.
    """

    def __init__(self, channel: ChannelConfig, n_platoon: int, step_s: float, seed: int,
                 capacity: int):
        super().__init__(channel, n_platoon, step_s, seed)
        self.lib, self.vector = _library()
        self.capacity = capacity
        self.step_s = step_s
        self.node_of: dict[str, int] = {}
        self.lib.Setup(capacity, channel.tx_power_dbm, channel.carrier_hz,
                       max(8, channel.beacon_bits // 8), seed + 1)

    def step(self, t: float, links: LinkGraph, access: np.ndarray | None = None,
             data: list[tuple[int, int]] = ()) -> tuple[np.ndarray, dict]:
        """(delivered[receiver, sender] for platoon vehicles, this step's beacon records);
        ``data`` does not enter ns-3 (data stays on the abstract network)."""
        c, n = self.channel, self.n
        nv = links.nodes.n_vehicles
        names = links.nodes.names[:nv]
        pos = links.nodes.position[:nv]
        if access is None:
            access = self.draw_access(nv, pos)
        for name in names:
            if name not in self.node_of:
                if len(self.node_of) >= self.capacity:
                    raise RuntimeError(f"ns-3 backend: more than {self.capacity} vehicles; "
                                       "its node pool is sized from the scenario")
                self.node_of[name] = len(self.node_of)
        lost_markov = self.links_lost()
        x = np.full(self.capacity, PARKED_M) * (1 + np.arange(self.capacity))
        y = np.zeros(self.capacity)
        nodes = np.array([self.node_of[name] for name in names], dtype=int)
        x[nodes], y[nodes] = pos[:, 0], pos[:, 1]
        offsets = (access // c.channels) * c.slot_s
        vec = self.vector
        self.lib.Step(vec["double"](x.tolist()), vec["double"](y.tolist()),
                      vec["int"](nodes.tolist()), vec["double"](offsets.tolist()),
                      self.step_s)
        vehicle_of = np.full(self.capacity, -1)
        vehicle_of[nodes] = np.arange(nv)
        got = np.zeros((n, n), dtype=bool)
        rx = vehicle_of[np.array(list(self.lib.g_rx_receiver), dtype=int)]
        tx = vehicle_of[np.array(list(self.lib.g_rx_sender), dtype=int)]
        keep = (rx >= 0) & (rx < n) & (tx >= 0) & (tx < n)
        got[rx[keep], tx[keep]] = True

        pair = ~links.v2i & (links.src < n) & (links.dst < n)
        j, i, d = links.src[pair], links.dst[pair], links.distance_m[pair]
        success = got[i, j] & ~lost_markov[j, i]
        delivered = np.zeros((n, n), dtype=bool)
        delivered[i[success], j[success]] = True
        loss = ch.path_loss_db(d, c.carrier_hz, 0.0, c.min_distance_m)
        records = {"t": np.full(len(j), t), "sender": j, "receiver": i, "distance_m": d,
                   "sinr_db": ch.sinr_db(c.tx_power_dbm, loss, self.noise_dbm),
                   "n_contending": np.zeros(len(j), dtype=int), "success": success}
        return delivered, records

    def close(self) -> None:
        self.lib.Finish()


def make_beacon_exchange(channel: ChannelConfig, n_platoon: int, step_s: float, seed: int,
                         capacity: int) -> BeaconExchange:
    """The run's beacon exchange: the abstract one, or ns-3's for ``backend = "ns3"``."""
    if channel.backend == "ns3":
        if not ns3_available():
            raise RuntimeError(f"channel.backend = 'ns3' needs the ns3 package: {INSTALL_HINT}")
        return Ns3BeaconExchange(channel, n_platoon, step_s, seed, capacity)
    return BeaconExchange(channel, n_platoon, step_s, seed)
