/**
 * The pulley-ratio design tool (paper §II.C): for the actuator limits and the design load typed in, the
 * cost J(γa, γb) = max‖ν_a‖∞ + max‖ν_b‖∞ (Eq. 8) over the ratios, its minimum J* and the flat region around
 * it, the ratios the tie-break picks and the pulley loads they give, beside the built and the paper's ratios.
 */
import { ApiError, get } from "../../api/client";
import { fixed, h, replaceChildren } from "../../dom";
import type { Params } from "../../router";
import { notice } from "../../ui/layout";
import { debounce, DESIGN_FIELDS, designQuery } from "./design_query";
import { colourTop, drawLandscape, MARKERS, type Design } from "./landscape";

const RECOMPUTE_DELAY_MS = 400;
const CANVAS_HEIGHT_PX = 480;

type Evaluation = Design["chosen"];

const range = ([low, high]: number[]): string => `${fixed(low, 3)} – ${fixed(high, 3)}`;

function evaluationRows(design: Design): HTMLElement[] {
  const row = (name: string, e: Evaluation, testid?: string) =>
    h(
      "tr",
      { "data-testid": testid },
      h("td", {}, name),
      h("td", { class: "num" }, `${fixed(e.gamma_a, 3)}, ${fixed(e.gamma_b, 3)}`),
      h("td", { class: "num" }, fixed(e.j, 4)),
      h("td", { class: "num" }, `${fixed(e.pulley_a.peak_torque_nm, 2)} N·m · ${fixed(e.pulley_a.peak_speed_rad_s, 2)} rad/s · ν ${fixed(e.pulley_a.nu_max, 3)}`),
      h("td", { class: "num" }, `${fixed(e.pulley_b.peak_torque_nm, 2)} N·m · ${fixed(e.pulley_b.peak_speed_rad_s, 2)} rad/s · ν ${fixed(e.pulley_b.nu_max, 3)}`),
      h("td", {}, h("span", { class: `pill ${e.within_limits ? "ok" : "bad"}` }, e.within_limits ? "yes" : "no")),
      h("td", {}, e.in_optimal_region ? "yes" : "no"),
    );
  return [row("Chosen", design.chosen), row("Built", design.built), row("Paper", design.paper)];
}

function numbers(design: Design): HTMLElement {
  const region = design.optimal_region;
  return h(
    "div",
    { class: "design-numbers" },
    h(
      "dl",
      { class: "facts" },
      h("dt", {}, "J* (lowest cost)"),
      h("dd", { "data-testid": "design-jmin" }, fixed(design.j_min, 4)),
      h("dt", {}, "Floor max|τ_h| / τ_lim"),
      h("dd", {}, fixed(design.j_floor, 4), design.j_min - design.j_floor < 1e-3 ? h("span", { class: "muted" }, " (J* is on the floor: the hip moment limits it)") : null),
      h("dt", {}, "Optimal region (J ≤ J* + " + String(region.tolerance) + ")"),
      h("dd", { "data-testid": "design-region" }, `γa ${range(region.gamma_a)}, γb ${range(region.gamma_b)}`),
      h("dd", { class: "muted" }, `${region.n_points.toLocaleString()} points at step ${region.grid_step}${region.at_scan_edge ? "; the region reaches the edge of the scanned range" : ""}`),
      h("dt", {}, "Chosen ratios"),
      h("dd", { "data-testid": "design-chosen" }, `γa ${fixed(design.chosen.gamma_a, 3)}, γb ${fixed(design.chosen.gamma_b, 3)} (J ${fixed(design.chosen.j, 4)})`),
      h("dt", {}, "Minimum found at"),
      h("dd", {}, `γa ${fixed(design.argmin.gamma_a, 4)}, γb ${fixed(design.argmin.gamma_b, 4)}`),
    ),
    h("p", { class: "muted tie-break" }, `Tie-break: ${design.tie_break}.`),
  );
}

function loadsTable(design: Design): HTMLElement {
  return h(
    "table",
    { class: "list design-loads" },
    h("thead", {}, h("tr", {}, ["Ratios", "γa, γb", "J", "Pulley A peak", "Pulley B peak", "Within limits", "In region"].map((t) => h("th", {}, t)))),
    h("tbody", {}, evaluationRows(design)),
  );
}

export function designPage(root: HTMLElement, _params: Params): () => void {
  const inputs = new Map<string, HTMLInputElement>();
  const fields = DESIGN_FIELDS.map((field) => {
    const input = h("input", { name: field.name, type: "number", inputmode: "decimal", step: field.step, min: String(field.min), max: String(field.max), value: String(field.initial), "data-testid": field.testid });
    inputs.set(field.name, input);
    return h("label", {}, `${field.label} (${field.unit})`, input);
  });
  const status = h("div", { class: "design-status", role: "status" });
  const canvas = h("canvas", { class: "landscape-canvas", "aria-label": "Heat map of the cost J over the pulley ratios" });
  const canvasBox = h("div", { class: "landscape", "data-testid": "design-landscape" }, canvas);
  const caption = h("p", { class: "muted legend" });
  let zoomed = false;
  const viewButton = h("button", { type: "button", class: "view-toggle", "data-testid": "design-zoom" }, "Zoom to the optimum");
  const details = h("div", {});
  const loads = h("div", {});
  root.replaceChildren(
    h(
      "section",
      { class: "design" },
      h("h1", {}, "Pulley-ratio design"),
      h("p", { class: "muted" }, "J(γa, γb) = max_t‖ν_a‖∞ + max_t‖ν_b‖∞ with ν = (q̇ / q̇_lim, τ / τ_lim) per driving pulley (paper Eq. 6–8), over Winter's stride scaled to the design user: the sum of the two pulleys' worst normalised loads, lower is better. A pulley stays within its actuator's limits when its max ‖ν‖∞ ≤ 1 (see the loads below)."),
      h("div", { class: "card row design-inputs" }, fields, status),
      h("div", { class: "split design-split" }, h("div", { class: "card" }, h("div", { class: "row landscape-head" }, h("h2", {}, "Cost J(γa, γb)"), viewButton), canvasBox, caption), h("div", { class: "card" }, details)),
      h("div", { class: "card" }, h("h2", {}, "Pulley loads over the design stride"), loads),
    ),
  );

  let design: Design | null = null;
  let request = 0;
  const landscape = (d: Design) => (zoomed ? d.landscape_zoom : d.landscape);
  const draw = () => {
    if (design) drawLandscape(canvas, design, landscape(design), Math.max(320, Math.floor(canvasBox.clientWidth)), CANVAS_HEIGHT_PX);
  };
  const legend = (d: Design) =>
    replaceChildren(
      caption,
      MARKERS.map((m) => h("span", { class: "legend-item" }, h("span", { class: `marker ${m.shape}`, style: `background: ${m.colour}` }), m.label)),
      h("span", { class: "legend-item" }, h("span", { class: "swatch dashed region" }), "Optimal region (bounding box)"),
      h("span", {}, `Colour: J from ${fixed(d.j_min, 2)} (dark) to ≥ ${fixed(colourTop(landscape(d)), 2)} (yellow).`),
    );
  viewButton.addEventListener("click", () => {
    zoomed = !zoomed;
    viewButton.textContent = zoomed ? "Show the whole range" : "Zoom to the optimum";
    if (design) legend(design);
    draw();
  });
  const show = (next: Design) => {
    design = next;
    draw();
    legend(next);
    replaceChildren(details, h("h2", {}, "Optimum"), numbers(next));
    replaceChildren(loads, loadsTable(next));
  };
  const recompute = async () => {
    const values: Record<string, string> = {};
    for (const [name, input] of inputs) values[name] = input.value;
    const { query, errors } = designQuery(values);
    for (const [name, input] of inputs) {
      if (errors.has(name)) input.setAttribute("aria-invalid", "true");
      else input.removeAttribute("aria-invalid");
    }
    if (errors.size) {
      status.replaceChildren(notice([...errors.values()].join("; "), "error"));
      return;
    }
    const mine = ++request;
    status.replaceChildren(notice("Computing…"));
    try {
      const next = await get<Design>(`/design/pulley-ratio${query ? `?${query}` : ""}`);
      if (mine !== request) return;
      status.replaceChildren();
      show(next);
    } catch (error) {
      if (mine !== request) return;
      if (error instanceof ApiError) for (const f of error.fields) inputs.get(f.field)?.setAttribute("aria-invalid", "true");
      status.replaceChildren(notice((error as Error).message, "error"));
    }
  };
  const later = debounce(() => void recompute(), RECOMPUTE_DELAY_MS);
  for (const input of inputs.values()) input.addEventListener("input", () => later.call());
  const observer = typeof ResizeObserver !== "undefined" ? new ResizeObserver(() => draw()) : null;
  observer?.observe(canvasBox);
  void recompute();
  return () => {
    request++;
    later.cancel();
    observer?.disconnect();
  };
}
