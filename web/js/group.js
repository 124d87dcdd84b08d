// Group commands: one REST request per UAV (a few at a time, so a large group does
// not flood the server), each UAV's outcome kept, and a one-line report naming the
// UAVs that refused.

const PARALLEL_REQUESTS = 8;

/** Runs `send(id)` for every id; resolves to [{id, ok, error}] in the ids' order. */
export async function runForEach(ids, send) {
  const results = new Array(ids.length);
  let next = 0;
  const worker = async () => {
    while (next < ids.length) {
      const i = next++;
      try {
        await send(ids[i]);
        results[i] = { id: ids[i], ok: true, error: null };
      } catch (e) {
        results[i] = { id: ids[i], ok: false, error: e };
      }
    }
  };
  await Promise.all(Array.from({ length: Math.min(PARALLEL_REQUESTS, ids.length) }, worker));
  return results;
}

/** `Hover → 5 UAVs: 4 accepted, 1 refused: uav-3 (422 unprocessable: …)`. */
export function describeResults(label, results) {
  const refused = results.filter((r) => !r.ok);
  const head = `${label} → ${results.length} UAV${results.length === 1 ? '' : 's'}: ${results.length - refused.length} accepted`;
  if (!refused.length) return head;
  const why = refused.map((r) => {
    const e = r.error;
    const code = e && e.status !== undefined ? `${e.status} ${e.code}: ` : '';
    return `${r.id} (${code}${e ? e.message : 'failed'})`;
  });
  return `${head}, ${refused.length} refused: ${why.join('; ')}`;
}
