// Putting the held object down, releasing it, and the demo: the Grasp card's second row.
// What is held is the controller's own account (GET state: control.held).

const $ = (sel) => document.querySelector(sel);

function target() {
  const vals = ["x", "y", "z"].map((k) => $(`#place-${k}`).value.trim());
  if (vals.every((v) => v === "")) return {}; // a free spot near where it was taken
  const [x_mm, y_mm, z_mm] = vals.map((v) => (v === "" ? 0 : Number(v)));
  return { x_mm, y_mm, z_mm };
}

export function initPlace(api, act) {
  $("#place-start").addEventListener("click", () =>
    act("Place", () => api.post("place", target())),
  );
  $("#release").addEventListener("click", () => act("Release", () => api.post("release")));
  $("#demo-start").addEventListener("click", () =>
    act("Demo", () => api.post("demo", { cycles: Number($("#demo-cycles").value) || 5 })),
  );
  $("#demo-cancel").addEventListener("click", () => act("Stop demo", () => api.post("demo/cancel")));
}

export function renderPlace(control, estop) {
  const held = control.held || null;
  const busy = !!(control.grasp || control.place || control.demo || estop.latched);
  $("#place-start").disabled = busy || held === null;
  $("#release").disabled = busy;
  $("#demo-start").disabled = busy;
  $("#demo-cancel").disabled = !control.demo;
  const line = $("#held");
  line.classList.toggle("held", held !== null);
  line.textContent = held
    ? `Held (grasp ${held.grasp}), ${held.size_mm} mm across the jaws`
    : control.place
      ? "Putting it down…"
      : "Nothing held";
  if (control.demo) line.textContent += ` · demo ${control.demo} running`;
}
