/** What to say when there is no report to show, in plain words. */
import { ApiError } from "../../api/client";

export function reportMessage(error: unknown): string {
  if (error instanceof ApiError) {
    if (error.status === 409) return "The report appears once each leg has completed a stride. Let the patient walk a little longer, then refresh.";
    if (error.status === 404) return "This session was never recorded, so there is no report. Start the session and let the patient walk to record one.";
    return `The report could not be loaded: ${error.message}`;
  }
  return `The report could not be loaded: ${(error as Error).message}`;
}
