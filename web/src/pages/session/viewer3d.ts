/**
 * The 3D view: Viser's scene of the orthosis (`/api/v1/viewer3d/`, same origin) in an iframe, made to follow
 * this session (`POST /viewer3d/follow`) before it loads. Collapsible, so it does not take the tablet's screen;
 * whether it is open is remembered on this browser. The iframe loads only while open.
 */
import { API, post } from "../../api/client";
import { h } from "../../dom";
import { notice } from "../../ui/layout";

const OPEN_KEY = "cowalk.session.viewer3d.open";

function rememberedOpen(): boolean {
  try {
    return window.localStorage.getItem(OPEN_KEY) !== "false";
  } catch {
    return true;
  }
}

export function viewer3dPanel(sessionId: number): HTMLElement {
  const frame = h("iframe", {
    class: "viewer3d-frame",
    "data-testid": "viewer3d",
    title: "3D view of the orthosis",
    referrerpolicy: "same-origin",
  });
  const message = h("div");
  const details = h(
    "details",
    { class: "card viewer3d", open: rememberedOpen() },
    h("summary", {}, "3D view"),
    message,
    frame,
  );
  let following = false;
  const show = async () => {
    if (!details.open) {
      // Unload the scene while closed: WebGL costs the tablet's battery and the charts' frame rate.
      frame.removeAttribute("src");
      return;
    }
    try {
      if (!following) await post("/viewer3d/follow", { session_id: sessionId });
      following = true;
      message.replaceChildren();
    } catch (error) {
      message.replaceChildren(notice(`The 3D view could not follow this session: ${(error as Error).message}`, "error"));
    }
    if (details.open && !frame.getAttribute("src")) frame.src = `${API}/viewer3d/`;
  };
  details.addEventListener("toggle", () => {
    try {
      window.localStorage.setItem(OPEN_KEY, String(details.open));
    } catch {
      // private mode: not remembered
    }
    void show();
  });
  void show();
  return details;
}
