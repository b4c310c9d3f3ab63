/** Devices: each registered bridge and the state of its link (browser ↔ server ↔ bridge ↔ device). */
import { get, type Device, type DeviceLink } from "../api/client";
import { h, replaceChildren } from "../dom";
import { localTime } from "../ui/format";
import { notice } from "../ui/layout";

const REFRESH_MS = 2000;

export function linkLabel(link: DeviceLink | null): { text: string; kind: "ok" | "warn" | "bad" } {
  if (!link) return { text: "unknown", kind: "warn" };
  const state = String(link.state);
  if (state === "connected") return { text: "linked", kind: "ok" };
  if (state === "lost") return { text: "link lost", kind: "bad" };
  if (state === "disconnected") return { text: "disconnected", kind: "warn" };
  return { text: state, kind: "warn" };
}

export function devicesPage(root: HTMLElement): () => void {
  const body = h("tbody");
  const status = h("div");
  const table = h(
    "table",
    { class: "list", "data-testid": "devices" },
    h("thead", {}, h("tr", {}, h("th", {}, "Serial"), h("th", {}, "Name"), h("th", {}, "Link"), h("th", {}, "Samples"), h("th", {}, "Lost batches"), h("th", {}, "Registered"))),
    body,
  );
  root.replaceChildren(h("section", {}, h("h1", {}, "Devices"), status, table));
  let stopped = false;
  let timer: number | undefined;
  const refresh = async () => {
    try {
      const devices = await get<{ data: Device[] }>("/devices?limit=200");
      const links = await Promise.all(
        devices.data.map((d) => get<DeviceLink>(`/devices/${d.id}/link`).catch(() => null)),
      );
      replaceChildren(
        body,
        devices.data.map((device, i) => {
          const link = links[i] ?? null;
          const label = device.revoked_at ? { text: "revoked", kind: "bad" as const } : linkLabel(link);
          return h(
            "tr",
            { dataset: { serial: device.serial } },
            h("td", {}, device.serial),
            h("td", {}, device.name),
            h("td", {}, h("span", { class: `pill ${label.kind}`, "data-testid": "link-state" }, label.text)),
            h("td", { class: "num" }, link ? String(link.samples) : "—"),
            h("td", { class: "num" }, link ? String(link.lost_batches) : "—"),
            h("td", {}, localTime(device.created_at)),
          );
        }),
      );
      status.replaceChildren();
    } catch (error) {
      status.replaceChildren(notice((error as Error).message, "error"));
    }
    if (!stopped) timer = window.setTimeout(refresh, REFRESH_MS);
  };
  void refresh();
  return () => {
    stopped = true;
    window.clearTimeout(timer);
  };
}
