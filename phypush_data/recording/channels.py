"""Channel names and the schema each one carries: the layout of a PhyPush recording."""
from __future__ import annotations

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

from phypush_data._pb.phypush.v1.push_pb2 import PushEvent, PushHeader
from phypush_data._pb.phypush.v1.samples_pb2 import EndEffectorStateBlock, ObjectTruthBlock
from phypush_data._pb.phypush.v1.session_pb2 import SessionInfo

SESSION = "/phypush/session"  # SessionInfo, once, first
PUSH = "/phypush/push"  # PushHeader, once per push
EVENTS = "/phypush/events"  # PushEvent: start, contact, end, reference windows
EE_STATE = "/phypush/ee_state"  # EndEffectorStateBlock
SIM_OBJECT = "/phypush/sim/object"  # ObjectTruthBlock (simulation only)
TF = "/tf"  # foxglove.FrameTransforms, for viewers; rebuilt from the blocks, never read back

# topic -> protobuf message class; a file whose channels use other schemas is foreign.
SCHEMAS = {
    SESSION: SessionInfo,
    PUSH: PushHeader,
    EVENTS: PushEvent,
    EE_STATE: EndEffectorStateBlock,
    SIM_OBJECT: ObjectTruthBlock,
    TF: FrameTransforms,
}

PROFILE = "phypush"  # MCAP header profile of our files
WORLD_FRAME = "world"
EE_FRAME = "ee"
OBJECT_FRAME = "object"
