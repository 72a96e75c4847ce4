MODULE PICKFIRST_SEARCH

!////////////////////////////////////////////////////////////////////////////////
!// pickfirst extension to open_abb's SERVER.mod: instruction code 40, a guarded
!// move (SearchL on a digital input). See docs/protocols/abb-rapid.md.
!//
!//   request  "40 x y z q1 q2 q3 q4 #"        mm, quaternion scalar first, in the
!//                                            current work object, current tool
!//   reply    "40 1 <hit> x y z q1 q2 q3 q4"  hit 1: the contact input rose and the
!//                                            robot stopped; 0: it reached the
!//                                            target without contact. x..q4: the
!//                                            pose where the robot stopped.
!//
!// Install:
!//  1. Load this module into the task that runs SERVER.mod (same task: the PERS
!//     data below and clientSocket are SERVER.mod's own). SERVER.mod must have
!//     open_abb PR #15 (its error handler sets reconnected := FALSE).
!//  2. Name your contact sensor's digital input: replace diPickfirstContact below
!//     (e.g. a vacuum switch, a compliance sensor, a force threshold output).
!//  3. Add this case to SERVER.mod's "TEST instructionCode" block, e.g. after
!//     CASE 9:
!//
!//         CASE 40: !pickfirst guarded move (SearchL), PICKFIRST_SEARCH.mod
!//             IF nParams = 7 THEN
!//                 PickfirstSearch params, addString;
!//                 ok := SERVER_OK;
!//             ELSE
!//                 ok := SERVER_BAD_MSG;
!//             ENDIF
!//
!// Errors never leave this procedure. SERVER.mod's main ERROR handler would
!// close the sockets, wait for the next client and RETRY the call: a new SearchL
!// to the old target as soon as any client connects, and its "40 1 ..." reply as
!// the first bytes of that connection, answering nothing the client asked. So:
!//  - ERR_WHLSEARCH (the target reached without an edge) is the reply hit 0;
!//  - any other error (a motion error of SearchL: collision, limits, ...) closes
!//    the client socket here and returns. SERVER.mod then sends nothing (it sends
!//    only on a connected socket), the driver sees the drop during SearchL as an
!//    arm fault, and SERVER.mod's next SocketReceive fails on the closed socket:
!//    its handler listens again and RETRYs only that receive. The robot stays
!//    where the error stopped it.
!//  - pfSearchBusy marks a call as consumed before SearchL. Should an error
!//    still escape (raised inside the error handler below), the RETRYed call
!//    finds the mark, does not move, and closes the socket as above.
!////////////////////////////////////////////////////////////////////////////////

!// SERVER.mod's data (PERS of one name are one object in the task)
PERS tooldata currentTool;
PERS wobjdata currentWobj;
PERS speeddata currentSpeed;

!// TRUE from the start of a search until it has answered or failed
LOCAL VAR bool pfSearchBusy := FALSE;

PROC PickfirstSearch(num params{*}, INOUT string reply)
    VAR robtarget toPoint;
    VAR robtarget hitPoint;
    VAR robtarget stopPoint;
    VAR jointtarget here;
    VAR num hit := 0;

    IF pfSearchBusy THEN
        !// SERVER.mod's RETRY of a search that failed: never move again
        PfSearchFailed "retried after an error";
        RETURN;
    ENDIF
    pfSearchBusy := TRUE;
    here := CJointT();
    toPoint := [[params{1},params{2},params{3}],
                [params{4},params{5},params{6},params{7}],
                [0,0,0,0],
                here.extax];
    IF DInput(diPickfirstContact) = 1 THEN
        !// already in contact: do not move
        hit := 1;
    ELSE
        hit := 1;
        !// \Stop: stiff stop on the rising edge; ERR_WHLSEARCH if the target is reached without one
        SearchL \Stop, diPickfirstContact \PosFlank, hitPoint, toPoint, currentSpeed, currentTool \WObj:=currentWobj;
    ENDIF
    stopPoint := CRobT(\Tool:=currentTool \WObj:=currentWobj);
    reply := NumToStr(hit,0) + " ";
    reply := reply + NumToStr(stopPoint.trans.x,2) + " ";
    reply := reply + NumToStr(stopPoint.trans.y,2) + " ";
    reply := reply + NumToStr(stopPoint.trans.z,2) + " ";
    reply := reply + NumToStr(stopPoint.rot.q1,4) + " ";
    reply := reply + NumToStr(stopPoint.rot.q2,4) + " ";
    reply := reply + NumToStr(stopPoint.rot.q3,4) + " ";
    reply := reply + NumToStr(stopPoint.rot.q4,4);
    pfSearchBusy := FALSE;
ERROR
    IF ERRNO = ERR_WHLSEARCH THEN
        !// no contact on the way: the robot is at toPoint; go on after SearchL
        hit := 0;
        TRYNEXT;
    ENDIF
    !// never RAISE: SERVER.mod's handler would RETRY this call (see the header)
    PfSearchFailed "SearchL error " + NumToStr(ERRNO,0);
    RETURN;
ENDPROC

!// A search that cannot answer: drop the client (no reply; the driver reports an
!// arm fault) and free the procedure for the next request. (TPWrite takes at most
!// 80 characters: an error here would escape the handler.)
LOCAL PROC PfSearchFailed(string why)
    TPWrite "PICKFIRST_SEARCH: " + why + ", socket closed";
    SocketClose clientSocket;
    pfSearchBusy := FALSE;
ENDPROC

ENDMODULE
