/** The fleet page before any actuator: how a gateway brings the first. */

import { Command, EmptyState } from "../../components/ui";

export function NoActuators() {
  const origin = location.origin;
  return (
    <EmptyState title="No actuators yet" icon="⚙">
      <p>
        Actuators appear here when a gateway uploads their first perturbation test. On the server, make a key for the
        gateway, then start the gateway with it:
      </p>
      <Command>ema keys create --role gateway</Command>
      <Command>{`ema gateway --backend ${origin} --api-key KEY`}</Command>
      <p class="muted small">
        To try it without hardware, add <code>--simulate 12</code> for simulated actuators, or run <code>ema demo</code>.
        A maintenance system can also register actuators with <code>POST /api/v1/actuators</code>.
      </p>
    </EmptyState>
  );
}
