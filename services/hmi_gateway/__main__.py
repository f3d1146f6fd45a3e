from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.node import HmiGatewayNode

raise SystemExit(HmiGatewayNode.main(HmiGatewayConfig))
