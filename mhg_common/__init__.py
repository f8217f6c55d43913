"""Pure code that gateway, vehicle_sim and mocap may all import (DESIGN §1): no state, no I/O,
no clock. Each formula or byte layout here exists once; the processes still meet only on the wire."""
