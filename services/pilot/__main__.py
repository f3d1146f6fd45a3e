from services.pilot.config import PilotConfig
from services.pilot.node import PilotNode

raise SystemExit(PilotNode.main(PilotConfig))
