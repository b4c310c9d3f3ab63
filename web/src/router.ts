/**
 * Hash routes (`#/patients`, `#/sessions/12`, `#/sessions/12/report`, ...): the server serves one page and
 * every deep link survives a reload. `matchRoute` is pure so the table is unit-tested.
 */

import type { User } from "./api/client";

export type Params = Record<string, string>;

/**
 * A screen: draws itself into `root` for the signed-in `user` (what their role may do) and returns what
 * undoes it (close sockets, stop timers).
 */
export type Page = (root: HTMLElement, params: Params, user: User) => (() => void) | void;

export interface Route {
  name: string;
  pattern: string;
}

export interface Match {
  name: string;
  params: Params;
}

/** `pattern` like `/sessions/:id/report`; returns the params, or null when `path` does not fit. */
export function matchPattern(pattern: string, path: string): Params | null {
  const want = pattern.split("/").filter(Boolean);
  const got = path.split("?")[0]!.split("/").filter(Boolean);
  if (want.length !== got.length) return null;
  const params: Params = {};
  for (let i = 0; i < want.length; i++) {
    const w = want[i]!;
    const g = decodeURIComponent(got[i]!);
    if (w.startsWith(":")) {
      if (!/^[\w-]+$/.test(g)) return null;
      params[w.slice(1)] = g;
    } else if (w !== g) {
      return null;
    }
  }
  return params;
}

export function matchRoute(routes: readonly Route[], hash: string): Match | null {
  const path = hash.replace(/^#/, "") || "/";
  for (const route of routes) {
    const params = matchPattern(route.pattern, path);
    if (params) return { name: route.name, params };
  }
  return null;
}

export function navigate(path: string): void {
  if (window.location.hash !== `#${path}`) window.location.hash = path;
}
