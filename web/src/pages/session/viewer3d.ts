/**
 * The 3D view: this session's own Viser scene of the orthosis in an iframe (same origin), at the page URL that
 * `POST /viewer3d/follow` answers before it loads. Collapsible, so it does not take the tablet's screen;
 * whether it is open is remembered on this browser. The iframe loads only while open.
 */
import { post, type Schemas } from "../../api/client";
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
  let pageUrl: string | null = null;
  const show = async () => {
    if (!details.open) {
      // Unload the scene while closed: WebGL costs the tablet's battery and the charts' frame rate.
      frame.removeAttribute("src");
      return;
    }
    try {
      if (!pageUrl) pageUrl = (await post<Schemas["FollowPublic"]>("/viewer3d/follow", { session_id: sessionId })).url;
      message.replaceChildren();
    } catch (error) {
      message.replaceChildren(notice(`The 3D view could not follow this session: ${(error as Error).message}`, "error"));
    }
    if (details.open && pageUrl && !frame.getAttribute("src")) frame.src = pageUrl;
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
